"""A sweep's summary: a row per run and, per grid point, the protocol's figures (docs/evaluation.md): the
aggregate of the good runs' final means with its min-max, and every planned run counted in the solved and
optimal counts, failed ones included."""

from __future__ import annotations

from typing import Any

from experiment.stats import aggregate


def summarise(runs: list[dict[str, Any]], points: list[tuple[str, dict[str, Any]]]) -> dict[str, Any]:
    """Per-run rows and, per grid point (name, values), the aggregate of the final evaluation means of its
    good runs, matched by name, the text typed ("1" and "1.0", both in an older plan, are two points).
    The aggregate's `n` counts the good runs, `failed` the others; `solved` (an env with a reward
    threshold) and `optimal` (an env with a model) count runs out of n + failed."""
    rows = []
    for r in runs:
        row = {
            "seed": r["seed"],
            **({"point": r["point"]} if r["point"] else {}),
            "ok": r["ok"],
            "out": r["out"],
            "attempts": r.get("attempts", 0),
        }
        if r["ok"]:
            row.update({k: r[k] for k in ("mean_return", "std_return", "num_timesteps", "train_seconds")})
            if r.get("solved") is not None:
                row["solved"] = r["solved"]
            if r.get("exact"):  # an env with a model: the greedy policy against the optimum
                row.update(optimal=r["exact"]["optimal"], gap=r["exact"]["gap"])
        else:  # every row has the contract's keys; a failed run has no return, and its steps may be unknown
            row.update(mean_return=None, num_timesteps=r.get("num_timesteps"), error=r["error"])
        rows.append(row)
    per_point = []
    for name, point in points:
        planned = [r for r in runs if r["name"] == name]
        good = [r for r in planned if r["ok"]]
        agg = aggregate([r["mean_return"] for r in good]) if good else None
        if agg is not None:
            agg["failed"] = len(planned) - len(good)
            solved = [r["solved"] for r in good if r.get("solved") is not None]
            if solved:  # runs whose final evaluation reached the env's reward threshold
                agg["solved"] = sum(solved)
            checked = [r["exact"] for r in good if r.get("exact")]
            if checked:  # runs whose greedy policy is optimal, on an env with a model (experiment/exact.py)
                agg["optimal"] = sum(c["optimal"] for c in checked)
        per_point.append({"point": point, "name": name, "aggregate": agg})
    summary: dict[str, Any] = {"seeds": rows}
    if [name for name, _ in points] == [""]:
        summary["aggregate"] = per_point[0]["aggregate"]
    else:
        summary["aggregate"] = {p["name"]: p["aggregate"] for p in per_point}
        summary["points"] = per_point
    return summary


def table(summary: dict[str, Any]) -> str:
    """The aggregate as a text table, one line per grid point; counts are out of every planned run. Columns
    are as wide as their widest cell: a grid point's name of more than 32 characters (two hyperparameters)
    pushed its numbers out from under their headings."""
    aggregates = summary["aggregate"]
    if aggregates is None or "mean" in aggregates:
        aggregates = {"": aggregates}
    counts = [k for k in ("solved", "optimal") if any(a is not None and k in a for a in aggregates.values())]
    cells = {}
    for name, agg in aggregates.items():
        if agg is not None:
            ci = f"[{agg['ci95_low']:.2f}, {agg['ci95_high']:.2f}]"
            cells[name] = ci, f"{agg['min']:.2f} to {agg['max']:.2f}"
    wide = max([32, *(len(name or "(all seeds)") for name in aggregates)])
    ci_wide = max([18, *(len(ci) for ci, _ in cells.values())])
    spread_wide = max([18, *(len(spread) for _, spread in cells.values())])
    head = f"{'grid point':<{wide}} {'runs':>13} {'mean':>9} {'median':>9} {'IQM':>9}   "
    head += f"{'95% CI of IQM':<{ci_wide}}"
    lines = [head + f" {'min-max':<{spread_wide}}" + "".join(f" {k:>8}" for k in counts)]
    for name, agg in aggregates.items():
        if agg is None:
            lines.append(f"{name or '(all seeds)':<{wide}} {0:>13}   every run failed")
            continue
        planned = agg["n"] + agg.get("failed", 0)
        runs = f"{agg['n']}" + (f" (+{agg['failed']} failed)" if agg.get("failed") else "")
        ci, spread = cells[name]
        shown = "".join(f" {f'{agg[k]}/{planned}' if k in agg else '-':>8}" for k in counts)
        lines.append(
            f"{name or '(all seeds)':<{wide}} {runs:>13} {agg['mean']:>9.2f} {agg['median']:>9.2f} "
            f"{agg['iqm']:>9.2f}   {ci:<{ci_wide}} {spread:<{spread_wide}}" + shown
        )
    return "\n".join(lines)

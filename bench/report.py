"""results.md and learning_curves.png from the raw results vs_sb3.py collects (bench/out/results.json).

Statistics by experiment/stats.py (docs/evaluation.md): count solved, median, IQM with its 95% percentile
bootstrap interval (2000 resamples, seed 0), min-max, the seeds named.
"""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Any

import common
import tabular_speed
from machine_info import describe

COMPARISONS = {
    "ac": ("ActorCritic vs SB3 A2C", "ActorCritic (its preset)", "SB3 A2C (rl-zoo3 hyperparameters)"),
    "dqn": ("DQN vs SB3 DQN", "DQN (its preset)", "SB3 DQN (rl-zoo3 hyperparameters)"),
}
TARGETS = {"ac": {"steps": 1.0, "seconds": 0.5}, "dqn": {"steps": 1.0, "seconds": 0.5}}
"""Issue 13: median steps to solve <= 1x SB3's, median seconds <= 0.5x."""
RAW = {
    "gym-sync": "raw: gymnasium SyncVectorEnv of 8 `gym.make` envs",
    "gym-native": "raw: gymnasium's native CartPoleVectorEnv, 8 envs",
    "sb3-dummy": "raw: SB3 DummyVecEnv of 8 envs (make_vec_env)",
}
MARGIN = 0.05
"""A ratio within 5% of its bound is met with no margin: measure a second sample before claiming it."""


def _ok(runs: list[dict[str, Any]], side: str) -> list[dict[str, Any]]:
    return [r for r in runs if r.get("side") == side and "error" not in r and "skipped" not in r]


def _to_solve(run: dict[str, Any], key: str) -> float:
    """Steps or seconds to solve; an unsolved run counts its final value (a lower bound)."""
    return (
        run[f"solve_{key}"] if run["solved"] else run["num_timesteps" if key == "steps" else "train_seconds"]
    )


def _protocol(values: list[float], seeds: list[int], solved: list[bool], digits: int) -> list[str]:
    from experiment.stats import protocol_report

    rep = protocol_report(values, seeds, solved)
    f = f"{{:,.{digits}f}}".format
    return [f(rep["median"]), f"{f(rep['iqm'])} [{f(rep['ci95_low'])}, {f(rep['ci95_high'])}]",
            f"{f(rep['min'])}-{f(rep['max'])}"]  # fmt: skip


def _judge(ratio: float, bound: float, failed: int = 0) -> str:
    if failed:  # a failed run's steps and seconds are unknown: the medians above leave it out
        return f"not judged: {failed} failed measurement(s) left out of the medians; re-run those seeds"
    if ratio > bound:
        return f"NOT met (gap {common.ratio_text(ratio / bound, 1.0)} the target)"
    return "met, no margin: measure a second sample" if ratio > bound * (1 - MARGIN) else "met"


def comparison(key: str, runs: list[dict[str, Any]], every: int, episodes: int) -> str:
    from experiment.stats import describe_seeds

    title, ours_name, theirs_name = COMPARISONS[key]
    lines = [f"## {title}\n"]
    rows, medians, failures = [], {}, 0
    for side, name in (("ours", ours_name), ("sb3", theirs_name)):
        ok, n = _ok(runs, side), len([r for r in runs if r.get("side") == side])
        if not ok:
            why = next((r.get("error") or r.get("skipped") for r in runs if r.get("side") == side), "not run")
            rows.append([name, f"0/{n}", f"not available: {why}", "", "", "", "", "", ""])
            continue
        seeds, solved = [r["seed"] for r in ok], [r["solved"] for r in ok]
        steps, seconds = [_to_solve(r, "steps") for r in ok], [_to_solve(r, "seconds") for r in ok]
        medians[side] = {"steps": statistics.median(steps), "seconds": statistics.median(seconds)}
        failed = n - len(ok)
        failures += failed
        rows.append([
            name, f"{sum(solved)}/{n}" + (f" ({failed} failed)" if failed else ""),
            *_protocol(steps, seeds, solved, 0), *_protocol(seconds, seeds, solved, 2),
        ])  # fmt: skip
    if len(medians) == 2:
        ratio = {k: medians["ours"][k] / medians["sb3"][k] for k in ("steps", "seconds")}
        bounds = TARGETS[key]
        shown = {k: common.ratio_text(ratio[k], bounds[k]) for k in ("steps", "seconds")}
        rows.append(["ratio ours/SB3 of the medians", "", shown["steps"], "", "", shown["seconds"], "", ""])
    headers = ["", "solved", "steps to solve: median", "IQM [95% CI]", "min-max",
               "seconds to solve: median", "IQM [95% CI]", "min-max"]  # fmt: skip
    lines.append(common.md_table(headers, rows))
    all_seeds = sorted({r["seed"] for r in runs})
    lines.append(
        f"\nSeeds {describe_seeds(all_seeds)}. Solved: mean greedy return >= 475 over {episodes} episodes, "
        f"evaluated every {every:,} steps (SB3: at the first rollout start past each multiple). An unsolved "
        "run counts its cap in steps and its final seconds (a lower bound on both)."
    )
    for side, name in (("ours", ours_name), ("sb3", theirs_name)):
        per_seed = [_per_seed(r) for r in sorted(runs, key=lambda r: r["seed"]) if r.get("side") == side]
        lines.append(f"- {name}, per seed: {', '.join(per_seed)}")
    targets = []
    for what, bound in TARGETS[key].items():
        if len(medians) < 2:
            targets.append([f"median {what} to solve <= {bound}x SB3's", "not measured", "-"])
            continue
        r = medians["ours"][what] / medians["sb3"][what]
        targets.append([f"median {what} to solve <= {bound}x SB3's", common.ratio_text(r, bound),
                        _judge(r, bound, failures)])  # fmt: skip
    lines.append("\n" + common.md_table(["target", "measured", ""], targets) + "\n")
    return "\n".join(lines)


def _per_seed(r: dict[str, Any]) -> str:
    if "error" in r or "skipped" in r:
        return f"{r['seed']}: failed ({r.get('error') or r['skipped']})"
    if r["solved"]:
        return f"{r['seed']}: {r['solve_steps']:,} in {r['solve_seconds']:.1f} s"
    return f"{r['seed']}: not solved ({r['num_timesteps']:,} steps, {r['train_seconds']:.1f} s)"


def startup(runs: list[dict[str, Any]]) -> str:
    rows = []
    names = (("ours", "actor-critic", "ours: ActorCritic"),
             ("baseline", "actor-critic", "ActorCritic at the --baseline tree"), ("sb3", "a2c", "SB3 A2C"),
             ("ours", "dqn", "ours: DQN"), ("baseline", "dqn", "DQN at the --baseline tree"),
             ("sb3", "dqn", "SB3 DQN"))  # fmt: skip
    for side, agent, name in names:
        ok = [r for r in _ok(runs, side) if r["agent"] == agent]
        if not ok and side == "baseline":
            continue
        if not ok:
            rows.append([name, "not available", "", "", "", ""])
            continue
        fixed = [r["construct_s"] + r["first_learn_s"] - r["second_learn_s"] for r in ok]
        rows.append(
            [
                name,
                f"{ok[0]['chunk']:,}",
                *(
                    common.fmt_spread([r[k] for r in ok], 3)
                    for k in ("construct_s", "first_learn_s", "second_learn_s")
                ),
                common.fmt_spread(fixed, 3),
            ]
        )
    return (
        "## Start-up: the fixed cost of a fresh process (imports excluded)\n\n"
        + common.md_table(["", "steps per learn()", "construction s", "first learn() s (one update, tracing)",
                           "second learn() s", "fixed cost s (construction + first - second)"], rows)
        + f"\n\n{len({r['seed'] for r in runs}) or 1} repeat(s), each its own process; medians (min-max). "
        "A2C: a learn() is one rollout and its update. DQN: after a learn() of the steps before learning "
        "starts (not shown), a learn() is train_freq steps ending in one block of gradient steps.\n"
    )  # fmt: skip


def throughput(runs: list[dict[str, Any]]) -> str:
    def rates(side: str) -> list[float]:
        return [r["steps_per_s"] for r in _ok(runs, side)]

    theirs = statistics.median(rates("sb3")) if rates("sb3") else None
    names = {"ours": "ours: ActorCritic, 8 envs, n_steps 5", "baseline": "ours at the --baseline tree",
             "sb3": "SB3 A2C, 8 envs, n_steps 5", **RAW}  # fmt: skip
    rows = []
    for side, name in names.items():
        values = rates(side)
        if not values:
            if side != "baseline":
                err = next((r["error"] for r in runs if r.get("side") == side and "error" in r), "not run")
                rows.append([name, f"not available: {err}", ""])
            continue
        ratio = f"{statistics.median(values) / theirs:.2f}x" if theirs else "-"
        rows.append([name, common.fmt_spread(values), ratio])
    ours, base = _ok(runs, "ours"), _ok(runs, "baseline")
    lines = [
        "## Throughput: training env steps per second\n",
        common.md_table(["", "steps/s", "/ SB3 A2C"], rows),
    ]
    lines.append(
        f"\n{len(ours)} repeat(s), each its own process, the sides alternating: a warm-up learn of "
        f"{runs[0].get('warmup', 0):,} steps, then {runs[0].get('steps', 0):,} timed steps (raw stepping: "
        "500 warm-up vector steps); medians (min-max)."
    )
    if ours:
        lines.append(
            f"Our agent steps `{', '.join(ours[0]['vector_env']) or '?'}` ({ours[0]['agents_file']})."
        )
    if base:
        new, old = statistics.median(rates("ours")), statistics.median(rates("baseline"))
        verdict = "met" if new >= (1 - MARGIN) * old else f"NOT met ({new / old:.3f}x)"
        lines.append(
            f"Baseline: {base[0]['agents_file']}.\n\n"
            + common.md_table(
                ["target", "measured", ""],
                [["throughput >= 0.95x the baseline's", f"{new / old:.3f}x", verdict]],
            )
        )
    return "\n".join(lines) + "\n"


def threads(runs: list[dict[str, Any]]) -> str:
    rows = []
    for side, name in (("ours", "ours: ActorCritic (TensorFlow)"), ("sb3", "SB3 A2C (torch)")):
        cells = []
        for k in (1, 2):
            values = [r["steps_per_s"] for r in _ok(runs, side) if r.get("threads") == k]
            cells.append(common.fmt_spread(values) if values else "not available")
        rows.append([name, *cells])
    return (
        "## Threads: training throughput (8 envs, n_steps 5) at 1 and 2 intra- and inter-op threads\n\n"
        + common.md_table(["", "1 thread (steps/s)", "2 threads (steps/s)"], rows)
        + "\n"
    )


def markdown(results: dict[str, Any], notes: str = "") -> str:
    m = results["machine"]
    at_once = results.get("parallel", 1)
    parts = [
        "# keras-actor-critic vs Stable-Baselines3 on CartPole-v1\n",
        f"- Date: {m['date']}",
        f"- Machine: {describe(m)}, {m['os']}; "
        f"load average at start {', '.join(f'{x:.2f}' for x in m['load_average_at_start'] or [])}",
        f"- Python {m['python']}, tensorflow {m['tensorflow']}, keras {m['keras']}, torch {m['torch']}, "
        f"stable-baselines3 {m['stable-baselines3']}, gymnasium {m['gymnasium']}, numpy {m['numpy']}",
        "- Threads: TensorFlow and torch each 1 intra- and 1 inter-op thread. Each measurement in its own "
        "process, "
        + (f"**{at_once} solve runs at a time** (their seconds are slower than alone); start-up and "
           "throughput one at a time." if at_once > 1 else "one at a time.")
        + " SB3 with rl-zoo3's hyperparameters (bench/zoo.py).",
        f"- Command: `{results.get('command', 'python bench/vs_sb3.py')}`\n",
    ]  # fmt: skip
    for key in ("ac", "dqn"):
        if key in results:
            parts.append(comparison(key, results[key], results["every"], results["episodes"]))
    for key, section in (("startup", startup), ("throughput", throughput), ("threads", threads)):
        if key in results:
            parts.append(section(results[key]))
    if "tabular" in results:
        parts.append(tabular_speed.section(results["tabular"]))
    if notes:
        parts.append("## Notes\n\n" + notes.strip() + "\n")
    return "\n".join(parts)


def figure(results: dict[str, Any], path: Path) -> None:
    """Greedy evaluation return against training seconds (top) and env steps (bottom), every run a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k for k in ("ac", "dqn") if k in results]
    if not keys:
        return
    fig, axes = plt.subplots(2, len(keys), figsize=(6 * len(keys), 7), squeeze=False)
    for col, key in enumerate(keys):
        title, ours_name, theirs_name = COMPARISONS[key]
        for side, name, color in (("ours", ours_name, "tab:blue"), ("sb3", theirs_name, "tab:orange")):
            for i, run in enumerate(_ok(results[key], side)):
                seconds, steps, mean = zip(*run["curve"], strict=True)
                label = name if i == 0 else None
                axes[0][col].plot(seconds, mean, "o-", color=color, ms=3, lw=1, alpha=0.6, label=label)
                axes[1][col].plot(steps, mean, "o-", color=color, ms=3, lw=1, alpha=0.6, label=label)
        for row, xlabel in enumerate(("training seconds (evaluation excluded)", "env steps")):
            ax = axes[row][col]
            ax.axhline(475, color="gray", ls="--", lw=1)
            ax.set(
                xlabel=xlabel,
                ylabel=f"mean greedy return ({results['episodes']} episodes)",
                title=title if row == 0 else None,
            )
            ax.grid(alpha=0.3)
        axes[0][col].legend(loc="best", fontsize=8)
    fig.suptitle(f"CartPole-v1, report seeds, {results['machine']['date']}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

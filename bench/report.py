"""results.md and learning_curves.png from the raw results vs_sb3.py collects (bench/out/results.json)."""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Any

import common
import tabular_speed

COMPARISONS = {
    "ac": ("ActorCritic vs SB3 A2C", "ActorCritic (its preset)", "SB3 A2C (rl-zoo3: 8 envs, ent_coef 0)"),
    "dqn": ("DQN vs SB3 DQN", "DQN (its preset)", "SB3 DQN (rl-zoo3 hyperparameters)"),
}
TARGETS = {"ac": {"seconds": 0.5, "steps": 1.0}, "dqn": {"seconds": 0.5}}
RAW = {
    "gym-sync": "raw: gymnasium SyncVectorEnv of 8 `gym.make` envs",
    "gym-native": "raw: gymnasium's native CartPoleVectorEnv, 8 envs",
    "sb3-dummy": "raw: SB3 DummyVecEnv of 8 envs (make_vec_env)",
}


def _ok(runs: list[dict[str, Any]], side: str) -> list[dict[str, Any]]:
    return [r for r in runs if r.get("side") == side and "error" not in r]


def _to_solve(runs: list[dict[str, Any]], key: str) -> list[float]:
    """Per run, steps or seconds to solve; an unsolved run counts its final value (a lower bound)."""
    return [r[key] if r["solved"] else r[f"final_{key}"] for r in runs]


def _per_seed(runs: list[dict[str, Any]]) -> str:
    return ", ".join(
        f"{r['steps']:,} in {r['seconds']:.1f} s" if r["solved"]
        else f"not solved (cap {r['cap']:,}, {r['final_seconds']:.1f} s)"
        for r in runs
    )  # fmt: skip


def comparison(key: str, runs: list[dict[str, Any]], every: int, episodes: int) -> str:
    title, ours_name, theirs_name = COMPARISONS[key]
    lines = [f"## {title}\n"]
    errors = [f"{r['side']} seed {r['seed']}: {r['error']}" for r in runs if "error" in r]
    rows, medians = [], {}
    for side, name in (("ours", ours_name), ("sb3", theirs_name)):
        ok = _ok(runs, side)
        n = len([r for r in runs if r.get("side") == side])
        if not ok:
            rows.append([name, f"0/{n}", "not available", "", "", ""])
            continue
        unsolved = sum(not r["solved"] for r in ok)
        note = f" ({unsolved} unsolved counted at their cap: a lower bound)" if unsolved else ""
        steps, seconds = _to_solve(ok, "steps"), _to_solve(ok, "seconds")
        medians[side] = {"steps": statistics.median(steps), "seconds": statistics.median(seconds)}
        rate = [r["final_steps"] / r["final_seconds"] for r in ok]
        rows.append([
            name, f"{len(ok) - unsolved}/{n}", common.fmt_spread(steps) + note, common.fmt_spread(seconds, 1),
            common.fmt_spread(rate), common.fmt_spread([r["eval_seconds"] for r in ok], 1),
        ])  # fmt: skip
    if len(medians) == 2:
        ratio = {k: medians["ours"][k] / medians["sb3"][k] for k in ("steps", "seconds")}
        rows.append(
            ["ratio ours/theirs (medians)", "", f"{ratio['steps']:.2f}x", f"{ratio['seconds']:.2f}x", "", ""]
        )
    headers = [
        "",
        "solved",
        "steps to solve",
        "training seconds to solve",
        "training steps/s (start-up incl.)",
        "eval s (excluded)",
    ]
    lines.append(common.md_table(headers, rows))
    lines.append(
        f"\nSolved: mean greedy return >= 475 over {episodes} episodes, evaluated every {every:,} steps; "
        "medians with (min-max) over seeds."
    )
    for side, name in (("ours", ours_name), ("sb3", theirs_name)):
        if _ok(runs, side):
            lines.append(f"- {name}, per seed: {_per_seed(_ok(runs, side))}")
    lines += [f"- error: {e}" for e in errors]
    targets = []
    for what, bound in TARGETS[key].items():
        if len(medians) < 2:
            targets.append([f"{what} to solve <= {bound}x theirs", "not measured", "-"])
            continue
        r = medians["ours"][what] / medians["sb3"][what]
        met = "met" if r <= bound else f"NOT met (gap {r / bound:.2f}x the target)"
        targets.append([f"{what} to solve <= {bound}x theirs", f"{r:.2f}x", met])
    lines.append("\n" + common.md_table(["target", "measured", ""], targets) + "\n")
    return "\n".join(lines)


def throughput(runs: list[dict[str, Any]]) -> str:
    def rates(side: str) -> list[float]:
        return [r["steps_per_s"] for r in _ok(runs, side)]

    theirs = statistics.median(rates("sb3")) if rates("sb3") else None
    rows = []
    names = {"ours": "ours: ActorCritic, 8 envs, n_steps 5", "sb3": "SB3 A2C, 8 envs, n_steps 5", **RAW}
    for side, name in names.items():
        values = rates(side)
        if not values:
            err = next((r["error"] for r in runs if r.get("side") == side and "error" in r), "not run")
            rows.append([name, f"not available: {err}", ""])
            continue
        ratio = f"{statistics.median(values) / theirs:.2f}x" if theirs else "-"
        rows.append([name, common.fmt_spread(values), ratio])
    ours = _ok(runs, "ours")
    lines = [
        "## Throughput: training env steps per second\n",
        common.md_table(["", "steps/s", "/ SB3 A2C"], rows),
    ]
    n = len(ours) or len(_ok(runs, "sb3"))
    lines.append(
        f"\n{n} repeat(s), each its own process: a warm-up learn of {runs[0].get('warmup', 0):,} steps, then "
        f"{runs[0].get('steps', 0):,} timed steps (raw stepping: 500 warm-up vector steps); "
        "medians (min-max)."
    )
    if ours:
        lines.append(f"Our agent steps `{', '.join(ours[0]['vector_env']) or '?'}`.")
    if theirs and rates("ours"):
        r = statistics.median(rates("ours")) / theirs
        met = "met" if r >= 2 else f"NOT met (gap: {2 / r:.2f}x short)"
        lines.append(
            "\n"
            + common.md_table(["target", "measured", ""], [["throughput >= 2x SB3 A2C", f"{r:.2f}x", met]])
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
    k, kt = results["args"]["tf_threads"], results["args"].get("torch_threads", 1)
    parts = [
        "# keras-actor-critic vs Stable-Baselines3\n",
        f"- Date: {m['date']}",
        f"- Machine: {m['nproc']} cores, {m['cpu']}, {m['os']}; "
        f"load average at start {', '.join(f'{x:.2f}' for x in m['load_average_at_start'] or [])}",
        f"- Python {m['python']}, tensorflow {m['tensorflow']}, keras {m['keras']}, torch {m['torch']}, "
        f"stable-baselines3 {m['stable-baselines3']}, gymnasium {m['gymnasium']}, numpy {m['numpy']}",
        f"- Threads: TensorFlow intra-op {k} and inter-op {k}; torch {kt} (set_num_threads, "
        f"set_num_interop_threads, OMP_NUM_THREADS={kt}). One measurement at a time, each in its own "
        "process.",
        f"- Command: `{results.get('command', 'python bench/vs_sb3.py')}`\n",
    ]
    for key in ("ac", "dqn"):
        if key in results:
            parts.append(comparison(key, results[key], results["every"], results["episodes"]))
    if "throughput" in results:
        parts.append(throughput(results["throughput"]))
    if "threads" in results:
        parts.append(threads(results["threads"]))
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
                axes[0][col].plot(seconds, mean, "o-", color=color, ms=3, lw=1, alpha=0.8, label=label)
                axes[1][col].plot(steps, mean, "o-", color=color, ms=3, lw=1, alpha=0.8, label=label)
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
    fig.suptitle(f"CartPole-v1, {results['machine']['date']}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

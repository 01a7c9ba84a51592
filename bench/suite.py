"""Ours against SB3 with rl-zoo3's hyperparameters on classic control and Box2D (issues 14 and 15).

    python bench/suite.py [--rows ac-acrobot,dqn-lunar|all|default] [--seeds 1000-1002] [--parallel 1]
                          [--resume] [--out bench/suite.md] [--quick] [--steps N] [--list] [--sides ours,sb3]

Every row trains ours (`make_agent(agent, env, seed=s).learn(budget)`: the preset) and SB3's algorithm with
rl-zoo3's hyperparameters (bench/zoo.py) for the row's budget on every report seed, each training in its own
process (bench/workers.py), ours and SB3's alternating seed by seed, TensorFlow and torch on 1 thread. After
training, both are judged by the same 20-episode greedy evaluation (`agents.evaluate`, episode seeds
10000-10019). The table gives per side the mean, IQM [95% bootstrap CI] and min-max of the per-seed returns,
the median steps and training seconds (construction included, evaluation excluded), and whether the row's
target is met: our mean >= the target, no seed failed to learn (a return below halfway from a random
policy's to rl-zoo3's score, or a failed measurement), and our median seconds <= the allowed share of SB3's.
A killed, crashed or timed-out measurement stays in the table as failed. Raw results: bench/out/suite.json
(with --quick: suite_quick.*), rewritten after every measurement; `--resume` keeps its finished
and failed measurements and runs the rest (and refuses rows, seeds or sides that would leave some of them
out); `--resume --retry-failed` runs the failed ones again, and the table says which were.
`--sides ours` (or `sb3`) runs one side only, for rows whose other side costs hours; the table then says
the other side was not measured, and no such row is met.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
from pathlib import Path
from typing import Any

import common
import workers
from machine_info import describe, same_machine
from suite_rows import ROWS, Row, pick_rows

WORKER = Path(workers.__file__).resolve()
EVAL_SEED, EPISODES = 10_000, 20
SIDES = ("ours", "sb3")


def key(result: dict[str, Any]) -> tuple:
    """What identifies a measurement across a resume."""
    return result["row"], result["side"], result["seed"], result["budget"], result["episodes"]


def random_returns(envs: list[str], episodes: int) -> dict[str, float]:
    """A uniformly random policy's mean return on the evaluation episodes: the floor of 'learned'."""
    import gymnasium as gym

    out = {}
    for env_id in envs:
        env = gym.make(env_id)
        env.action_space.seed(EVAL_SEED)
        total = 0.0
        for i in range(episodes):
            env.reset(seed=EVAL_SEED + i)
            done = False
            while not done:
                _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
                total, done = total + float(reward), terminated or truncated
        out[env_id] = total / episodes
    return out


def learned_bar(row: Row, random: dict[str, float]) -> float:
    return (random[row.env] + row.score) / 2


def plan(rows: list[Row], seeds: list[int], episodes: int, timeout: float | None,
         sides: tuple[str, ...] = SIDES) -> list[dict[str, Any]]:  # fmt: skip
    """One job per (row, seed, side), ours then SB3's for each seed."""
    jobs = []
    for row in rows:
        steps = row.budget
        for seed in seeds:
            for side in sides:
                task = dict(
                    row=row.id, side=side, seed=seed, env=row.env, budget=steps, episodes=episodes,
                    eval_seed=EVAL_SEED, threads=1,
                    **({"task": "train_ours", "agent": row.agent} if side == "ours"
                       else {"task": "train_sb3", "algo": row.algo}),
                    **({"defaults": True} if row.defaults else {}),
                )  # fmt: skip
                label = f"{row.id} {side} seed {seed}"
                jobs.append(dict(script=WORKER, task=task, timeout=timeout or 600 + steps / 20, label=label,
                                 group=(row.id, side), size=steps))  # fmt: skip
    return jobs


def missing_agents(rows: list[Row]) -> dict[str, str]:
    """Our agents this tree does not have (by agents.__all__, without importing TensorFlow)."""
    import agents

    names = set(getattr(agents, "__all__", ()))
    return {
        row.agent: f"agent {row.agent!r} does not exist in this tree (no agents.{workers.CLASSES[row.agent]})"
        for row in rows
        if names and workers.CLASSES[row.agent] not in names
    }


def run(args: argparse.Namespace, raw_path: Path) -> dict[str, Any]:
    rows = [dataclasses.replace(row, budget=args.steps or row.budget) for row in pick_rows(args.rows)]
    seeds = args.seeds
    jobs = plan(rows, seeds, args.episodes, args.timeout, args.sides)
    wanted = {key(j["task"]) for j in jobs}
    previous = common.load_json(raw_path) if args.resume and raw_path.is_file() else None
    # A failed measurement is a result too: kept, unless --retry-failed runs it again (the new one says so).
    measured = [r for r in (previous or {}).get("results", []) if "skipped" not in r]
    retry = {key(r): r["error"] for r in measured if "error" in r} if args.retry_failed else {}
    finished = [r for r in measured if key(r) not in retry]
    outside = sorted({f"{r['row']} {r['side']} {r['seed']}" for r in finished if key(r) not in wanted})
    if outside:  # the file is rewritten with this run's measurements only: they would be lost
        common.fail(f"--resume would drop finished measurements of {raw_path} ({', '.join(outside)}): "
                    "give --rows, --seeds and --sides that include them")  # fmt: skip
    kept = [r for r in finished if key(r) in wanted]
    results: dict[str, Any] = {
        "machine": common.machine(),
        "command": " ".join(["python bench/suite.py", *sys.argv[1:]]),
        "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        "rows": [dataclasses.asdict(row) | {"score": row.score} for row in rows],
        "seeds": seeds,
        "episodes": args.episodes,
        "parallel": args.parallel,
        "resumed": (previous or {}).get("resumed", []) + ([previous["machine"]["date"]] if previous else []),
        "resumed_machines": (previous or {}).get("resumed_machines", [])
        + ([previous["machine"]] if previous else []),
        "random": random_returns(sorted({row.env for row in rows}), args.episodes),
        "results": list(kept),
    }
    done = {key(r) for r in kept}
    jobs = [j for j in jobs if key(j["task"]) not in done]
    missing = missing_agents(rows)
    for job in [j for j in jobs if j["task"]["side"] == "ours" and j["task"]["agent"] in missing]:
        results["results"].append({**job["task"], "skipped": missing[job["task"]["agent"]]})
        jobs.remove(job)
    for agent, why in missing.items():
        common.log(f"skipping our side of the {agent} rows: {why}")
    common.log(
        f"{len(jobs)} measurements to run ({len(kept)} kept from {raw_path}), {args.parallel} at a time"
    )
    common.save_json(raw_path, results)

    def on_result(job: dict[str, Any], result: dict[str, Any]) -> str:
        if key(job["task"]) in retry:
            result = {**result, "earlier_failure": retry[key(job["task"])]}
        results["results"].append(result)
        common.save_json(raw_path, results)
        if "error" in result or "skipped" in result:
            return f"FAILED: {result.get('error') or result['skipped']}"
        return (
            f"mean {result['final_mean']:.1f} after {result['num_timesteps']:,} steps, "
            f"{result['train_seconds']:.1f} s of training"
        )

    common.run_many(jobs, args.parallel, on_result)
    return results


# ---- the table -----------------------------------------------------------------------------------------


def side_cells(
    runs: list[dict[str, Any]], seeds: list[int], bar: float, unrun: str = "not run"
) -> tuple[list[str], dict[str, Any]]:
    """mean, IQM [CI], min-max, learned k/n, steps, seconds of one side of a row; and its summary."""
    import numpy as np

    from experiment.stats import aggregate, bootstrap_ci

    ok = [r for r in runs if "error" not in r and "skipped" not in r]
    failed = [r for r in runs if "error" in r]
    if not ok:
        why = runs[0].get("skipped") or runs[0].get("error", "not run") if runs else unrun
        learned = f"0/{len(seeds)}" + (f" ({len(failed)} failed)" if failed else "")
        return [f"not measured: {why}", "", "", learned, "", ""], {"n_ok": 0, "failed": len(failed)}
    stats = aggregate([r["final_mean"] for r in ok])
    learned = sum(r["final_mean"] >= bar for r in ok)
    seconds = statistics.median(r["train_seconds"] for r in ok)
    cells = [
        f"{stats['mean']:,.1f}",
        f"{stats['iqm']:,.1f} [{stats['ci95_low']:,.1f}, {stats['ci95_high']:,.1f}]",
        f"{stats['min']:,.1f} to {stats['max']:,.1f}",
        f"{learned}/{len(runs)}" + (f" ({len(failed)} failed)" if failed else ""),
        f"{statistics.median(r['num_timesteps'] for r in ok):,.0f}",
        f"{seconds:,.1f}",
    ]
    mean_low = bootstrap_ci([r["final_mean"] for r in ok], np.mean)[0]  # the target is on the mean
    summary = {"n_ok": len(ok), "failed": len(failed), "learned": learned, "seconds": seconds, **stats,
               "mean_ci95_low": mean_low}  # fmt: skip
    return cells, summary


def below(value: float, bound: float) -> str:
    """'value < bound' with the decimals that tell them apart (93.46 < 93.5, not 93.5 < 93.5)."""
    digits = 1
    while digits < 4 and f"{value:,.{digits}f}" == f"{bound:,.{digits}f}":
        digits += 1
    return f"{value:,.{digits}f} < {bound:,.{digits}f}"


def verdict(row: Row, ours: dict[str, Any], theirs: dict[str, Any], n: int) -> str:
    if ours["n_ok"] == 0:
        return "not measured"
    misses = []
    target = theirs.get("mean", float("nan")) if row.defaults else row.target
    if not ours["mean"] >= target:
        misses.append(f"mean {below(ours['mean'], target)}" + (" (SB3's defaults)" if row.defaults else ""))
    if ours["failed"] or (ours["learned"] < n and not row.defaults):  # defaults: only "no worse than SB3's"
        misses.append(f"{n - ours['learned']} of {n} seeds did not learn")
    ratio = ours["seconds"] / theirs["seconds"] if theirs.get("n_ok") else None
    if ratio is None:
        misses.append("no SB3 seconds to compare")
    elif ratio > row.seconds_share:
        misses.append(f"seconds {common.ratio_text(ratio, row.seconds_share)} SB3's > {row.seconds_share}x")
    if misses:
        return "NOT met: " + "; ".join(misses)
    thin = ours["mean_ci95_low"] < target or ratio > 0.95 * row.seconds_share  # docs/evaluation.md
    return f"met ({common.ratio_text(ratio, row.seconds_share)} SB3's seconds)" + (
        ", no margin: measure a second sample" if thin else ""
    )


def markdown(results: dict[str, Any]) -> str:
    from experiment.stats import describe_seeds

    m, seeds = results["machine"], results["seeds"]
    at_once = results["parallel"]
    earlier = sorted({describe(e) for e in results.get("resumed_machines", []) if not same_machine(e, m)})
    lines = [
        "# Ours vs SB3 (rl-zoo3 hyperparameters): the suite\n",
        f"- Date: {m['date']}" + (f"; resumed a run of {', '.join(results['resumed'])}" if results["resumed"]
                                  else ""),
        *[f"- **The resumed run's measurements were taken on another machine**: {d}" for d in earlier],
        f"- Machine: {describe(m)}; Python {m['python']}, tensorflow {m['tensorflow']}, "
        f"keras {m['keras']}, torch {m['torch']}, stable-baselines3 {m['stable-baselines3']}, "
        f"gymnasium {m['gymnasium']}",
        f"- Report seeds {describe_seeds(seeds)}; each measurement its own process, ours and SB3's "
        "alternating seed by seed; TensorFlow and torch on 1 intra- and 1 inter-op thread; "
        + (f"**{at_once} measurements at a time** (seconds are slower than alone)" if at_once > 1
           else "one measurement at a time"),
        f"- Returns: mean greedy return over {results['episodes']} episodes (episode seeds "
        f"{EVAL_SEED}-{EVAL_SEED + results['episodes'] - 1}) after training, one value per seed; mean, "
        "IQM [95% bootstrap CI] and min-max are over seeds. Seconds: training, construction included, "
        "evaluation excluded. Steps and seconds: medians.",
        f"- Command: `{results['command']}`\n",
    ]  # fmt: skip
    if results["args"].get("steps"):
        lines.insert(
            -1,
            f"- **Budgets overridden** (`--steps {results['args']['steps']}`): not the rows' own, "
            "so the targets do not apply",
        )
    headers = ["row", "budget", "rl-zoo3", "side", "mean", "IQM [95% CI]", "min to max", "learned",
               "steps", "seconds", "target"]  # fmt: skip
    table, details = [], []
    sides = results["args"].get("sides", SIDES)
    for spec in results["rows"]:
        row = _row(spec)
        bar = learned_bar(row, results["random"])
        cells, summary = {}, {}
        for side in SIDES:
            runs = sorted((r for r in results["results"] if r["row"] == row.id and r["side"] == side),
                          key=lambda r: r["seed"])  # fmt: skip
            unrun = "not run" if side in sides else f"not run (--sides {','.join(sides)})"
            cells[side], summary[side] = side_cells(runs, seeds, bar, unrun)
            details.append(f"- {row.id} {side}: " + ", ".join(_per_seed(r) for r in runs))
        bound = "SB3's mean with its defaults" if row.defaults else f"{row.target:g}"
        target = f"{verdict(row, summary['ours'], summary['sb3'], len(seeds))} (target: mean >= {bound})"
        if results["args"].get("steps"):
            target = "does not apply (budget overridden): " + target
        name = f"{row.id}: {row.agent} vs SB3 {row.algo.upper()}, {row.env}"
        table.append([name, f"{row.budget:,}", f"{row.score:.1f}", "ours", *cells["ours"], target])
        table.append(["", "", "", "SB3", *cells["sb3"], ""])
    lines += [common.md_table(headers, table), "", "Per seed (return, steps, training seconds):", *details]
    bars = ", ".join(
        f"{spec['id']} {learned_bar(_row(spec), results['random']):,.1f}" for spec in results["rows"]
    )
    lines += [
        "",
        "'learned': the seeds whose return is at least halfway from a uniformly random policy's on the same "
        "episodes (" + ", ".join(f"{e} {v:,.1f}" for e, v in results["random"].items()) + ") to rl-zoo3's "
        f"score, i.e. at least: {bars}. rl-zoo3's score is the deterministic mean of one trained agent "
        "(its benchmark.md; LunarLander measured on -v2).",
    ]
    return "\n".join(lines) + "\n"


def _row(spec: dict[str, Any]) -> Row:
    """A row back from the raw JSON (its budget as run)."""
    return Row(**{k: v for k, v in spec.items() if k != "score"})


def _per_seed(r: dict[str, Any]) -> str:
    again = f", run again after a failure: {r['earlier_failure']}" if "earlier_failure" in r else ""
    if "error" in r or "skipped" in r:
        return f"{r['seed']}: failed ({r.get('error') or r['skipped']}{again})"
    return f"{r['seed']}: {r['final_mean']:,.1f} ({r['num_timesteps']:,}, {r['train_seconds']:,.0f} s{again})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", default="default", help="row ids, comma-separated, or all / default")
    parser.add_argument("--seeds", default="1000-1002", help="report seeds (>= 1000), e.g. 1000-1004")
    parser.add_argument("--parallel", type=int, default=1, choices=(1, 2), help="measurements at once")
    parser.add_argument("--sides", default="ours,sb3", help="ours,sb3 (default), or one of them alone")
    parser.add_argument("--resume", action="store_true", help="keep the measurements of --raw, run the rest")
    parser.add_argument(
        "--retry-failed", action="store_true", help="with --resume: run its failed ones again"
    )
    parser.add_argument("--out", type=Path, help="the markdown table (default bench/suite.md)")
    parser.add_argument("--raw", type=Path, help="raw JSON (default bench/out/suite.json)")
    parser.add_argument("--episodes", type=int, default=EPISODES, help="evaluation episodes per seed")
    parser.add_argument("--steps", type=int, help="train every row for N steps instead of its budget")
    parser.add_argument("--timeout", type=float, help="seconds per measurement (default 600 + budget/20)")
    parser.add_argument("--quick", action="store_true", help="smoke test: 2,000 steps, 1 seed, 3 episodes")
    parser.add_argument("--report", type=Path, help="only rewrite the table from this raw JSON")
    parser.add_argument("--list", action="store_true", help="list the rows and exit")
    args = parser.parse_args()
    common.stop_children_with_me()
    if args.list:
        for row in ROWS:
            extra = "" if row.default else "  (not in the default set)"
            print(f"{row.id:16} {row.agent:13} {row.env:26} {row.budget:>9,}  rl-zoo3 {row.score:g}{extra}")
        return
    asked = set(args.sides.split(","))
    if not asked <= set(SIDES):
        parser.error(f"--sides: give ours, sb3 or ours,sb3, not {args.sides!r}")
    args.sides = tuple(side for side in SIDES if side in asked)
    if args.retry_failed and not args.resume:
        parser.error("--retry-failed goes with --resume")
    args.seeds = common.require_seeds(common.parse_seeds(args.seeds), "report")
    common.require_positive(args, "steps", "episodes", "timeout")
    if args.quick:
        args.seeds, args.steps, args.episodes = args.seeds[:1], args.steps or 2000, min(args.episodes, 3)
    tag = "_quick" if args.quick else ""
    raw = args.raw or common.OUT / f"suite{tag}.json"
    out = args.out or (common.OUT / "suite_quick.md" if args.quick else common.BENCH / "suite.md")
    if not (args.report or args.resume or args.quick):  # a re-run once emptied a finished run's raw JSON
        common.refuse_to_overwrite(raw, "results", f"--resume keeps them, --report {raw} rewrites the table")
    results = common.load_json(args.report) if args.report else run(args, raw)
    text = markdown(results)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()

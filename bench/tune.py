"""Tune a deep preset on tuning seeds: a grid of hyperparameters, each (config, seed) its own process.

    python bench/tune.py --agent actor-critic --env CartPole-v1 --seeds 0-9 --budget 100000 \\
        --grid actor_learning_rate=1e-3,2e-3 --grid n_envs=4,8 [--set gamma=0.99] [--every 2500] \\
        [--threshold auto|none|X] [--episodes 20] [--sb3 a2c] [--parallel 2] [--out bench/out/tune_....json]

Each config is the agent's preset for the env (make_agent) with the --set values, then one combination of the
--grid values (JSON values: 1e-3, true, [64,64]; a list's commas stay inside its brackets). Only tuning seeds
(< 1000) are accepted: report seeds are for the figures reported afterwards (docs/evaluation.md). Evaluation
episodes reset with seeds 20000, 20001, ..., not the report's 10000-10019.

- Where the env has a threshold (gymnasium's reward_threshold, e.g. CartPole-v1 475, or --threshold X):
  evaluate every --every steps, stop at the first 20-episode greedy mean >= threshold; per config report the
  count solved and the steps to solve (an unsolved run counts its budget), best first: most solved, then
  the lowest median steps, then the lowest IQM.
- Otherwise (or --threshold none): train the budget, evaluate once; report the final greedy mean, best
  first by IQM, a config with failed runs after those without (a failed run's return is unknown).
With `--sb3 ALGO`, SB3's ALGO with rl-zoo3's hyperparameters runs on the same tuning seeds and episodes as
one more config, {"sb3": ALGO}: a bar measured where the candidates are (tuning episodes are not the
report's).
Statistics by experiment/stats.py: median, IQM [95% bootstrap CI], min-max, the seeds. Writes the raw runs
and the ranking as JSON (rewritten after every run).
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import common
import workers

from experiment.sweep import split_values

WORKER = Path(workers.__file__).resolve()
EVAL_SEED = 20_000


def value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_pairs(items: list[str], option: str, many: bool) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, rest = item.partition("=")
        if not sep or not key.strip() or not rest.strip():
            common.fail(f"{option} takes KEY={'V1,V2,...' if many else 'VALUE'}, got {item!r}")
        values = [value(v) for v in split_values(rest)] if many else value(rest.strip())
        out[key.strip()] = values
    return out


def configs(grid: dict[str, list[Any]], fixed: dict[str, Any]) -> list[dict[str, Any]]:
    names = list(grid)
    return [{**fixed, **dict(zip(names, combo, strict=True))} for combo in itertools.product(*grid.values())]


def threshold_of(text: str, env: str) -> float | None:
    if text == "none":
        return None
    if text != "auto":
        try:
            return float(text)
        except ValueError:
            common.fail(f"--threshold takes auto, none or a number, got {text!r}")
    import gymnasium as gym

    try:
        return gym.spec(env).reward_threshold
    except gym.error.Error as err:
        common.fail(f"unknown env {env!r}: {err}")
    return None


def rank(runs: list[dict[str, Any]], n_configs: int, threshold: float | None) -> list[dict[str, Any]]:
    """Per config, the protocol statistics of its runs, best first."""
    from experiment.stats import protocol_report

    table = []
    for i in range(n_configs):
        mine = [r for r in runs if r["config_index"] == i]
        ok = [r for r in mine if "error" not in r and "skipped" not in r]
        entry: dict[str, Any] = {"config_index": i, "config": mine[0]["overrides"] if mine else {},
                                 "runs": len(mine), "failed": len(mine) - len(ok)}  # fmt: skip
        if ok:
            seeds = [r["seed"] for r in ok]
            if threshold is None:
                entry["final_return"] = protocol_report([r["final_mean"] for r in ok], seeds)
            else:
                steps = [r["solve_steps"] if r["solved"] else r["num_timesteps"] for r in ok]
                entry["steps_to_solve"] = protocol_report(steps, seeds, [r["solved"] for r in ok])
            entry["train_seconds_median"] = statistics.median(r["train_seconds"] for r in ok)
        table.append(entry)

    def order(e: dict[str, Any]) -> tuple:
        if "final_return" in e:  # a failed run's return is unknown: fewer failures first, not survivors' IQM
            return (e["failed"], -e["final_return"]["iqm"], -e["final_return"]["mean"])
        if "steps_to_solve" in e:
            s = e["steps_to_solve"]
            return (-s["solved"] / e["runs"], s["median"], s["iqm"])
        return (float("inf"),)

    return sorted(table, key=order)


def show(ranking: list[dict[str, Any]]) -> str:
    from experiment.stats import format_report

    lines = []
    for place, e in enumerate(ranking, 1):
        stats = e.get("steps_to_solve") or e.get("final_return")
        what = "steps to solve" if "steps_to_solve" in e else "final return"
        body = (
            f"{what}: {format_report(stats, 0 if 'steps_to_solve' in e else 1)}" if stats else "no run ended"
        )
        failed = f", {e['failed']} failed" if e["failed"] else ""
        lines.append(f"{place:2}. {json.dumps(e['config'])}\n    {body}{failed}; "
                     f"median train s {e.get('train_seconds_median', float('nan')):.1f}")  # fmt: skip
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agent", required=True, help="a make_agent name, e.g. actor-critic, dqn, td3")
    parser.add_argument("--env", required=True, help="a gymnasium env id")
    parser.add_argument("--grid", action="append", default=[], help="KEY=V1,V2,... (repeatable)")
    parser.add_argument("--set", action="append", default=[], help="KEY=VALUE for every config (repeatable)")
    parser.add_argument("--seeds", default="0-9", help="tuning seeds (< 1000), default 0-9")
    parser.add_argument("--budget", type=int, required=True, help="env steps per run (the cap)")
    parser.add_argument("--every", type=int, help="steps between evaluations (default max(2500, budget/40))")
    parser.add_argument("--threshold", default="auto", help="auto (the env's reward_threshold), none, or X")
    parser.add_argument("--episodes", type=int, default=20, help="greedy evaluation episodes")
    parser.add_argument("--sb3", metavar="ALGO", help="also SB3's ALGO (rl-zoo3 hyperparameters): a bar")
    parser.add_argument("--parallel", type=int, default=1, choices=(1, 2), help="runs at once")
    parser.add_argument("--timeout", type=float, help="seconds per run (default 600 + budget/20)")
    parser.add_argument(
        "--out", type=Path, help="the JSON written (default bench/out/tune_AGENT_ENV_TIME.json)"
    )
    args = parser.parse_args()
    common.stop_children_with_me()
    seeds = common.require_seeds(common.parse_seeds(args.seeds), "tuning")
    common.require_positive(args, "budget", "every", "episodes", "timeout")  # --every 0 meant the default
    grid, fixed = parse_pairs(args.grid, "--grid", True), parse_pairs(args.set, "--set", False)
    threshold = threshold_of(args.threshold, args.env)
    every = (args.every or max(2500, args.budget // 40)) if threshold is not None else 0
    grid_configs = configs(grid, fixed)
    if args.sb3:
        import zoo

        try:
            zoo.hyperparameters(args.sb3, args.env)
        except KeyError as err:
            common.fail(f"--sb3: {err.args[0]}")
    stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S")
    out = args.out or common.OUT / f"tune_{args.agent}_{args.env}_{stamp}.json"
    common.refuse_to_overwrite(out, "runs", "give another --out")
    all_configs = grid_configs + ([{"sb3": args.sb3}] if args.sb3 else [])
    results: dict[str, Any] = {
        "machine": common.machine(), "command": " ".join(["python bench/tune.py", *sys.argv[1:]]),
        "agent": args.agent, "env": args.env, "budget": args.budget, "seeds": seeds, "threshold": threshold,
        "every": every, "episodes": args.episodes, "eval_seed": EVAL_SEED, "configs": all_configs, "runs": [],
    }  # fmt: skip
    jobs = []
    for seed in seeds:  # seed by seed, the configs alternating: a drift of the machine hits all alike
        for i, config in enumerate(all_configs):
            sb3 = "sb3" in config  # SB3's side: rl-zoo3's hyperparameters, slower than ours
            side = dict(task="train_sb3", algo=args.sb3) if sb3 else dict(task="train_ours", agent=args.agent)
            task = dict(**side, env=args.env, seed=seed, budget=args.budget, episodes=args.episodes,
                        eval_seed=EVAL_SEED, every=every, threshold=threshold, overrides=config,
                        config_index=i, threads=1)  # fmt: skip
            timeout = args.timeout or 600 + args.budget / (10 if sb3 else 20)
            label = f"SB3 {args.sb3} seed {seed}" if sb3 else f"config {i} seed {seed}"
            jobs.append(dict(script=WORKER, task=task, timeout=timeout, label=label, group=i, size=1))
    common.log(
        f"{len(all_configs)} configs x {len(seeds)} seeds = {len(jobs)} runs, {args.parallel} at a time"
    )

    def on_result(job: dict[str, Any], res: dict[str, Any]) -> str:
        if threshold is None:
            res.pop("curve", None)  # one point: the final evaluation, already in final_mean
        results["runs"].append(res)
        results["ranking"] = rank(results["runs"], len(all_configs), threshold)
        common.save_json(out, results)
        if "error" in res or "skipped" in res:
            return f"FAILED: {res.get('error') or res['skipped']}"
        if threshold is not None:
            return (
                f"solved at {res['solve_steps']:,}"
                if res["solved"]
                else f"not solved by {res['num_timesteps']:,}"
            )
        return f"final mean {res['final_mean']:.1f}"

    common.run_many(jobs, args.parallel, on_result)
    print(show(results["ranking"]))
    print(f"\nwritten: {out}")


if __name__ == "__main__":
    main()

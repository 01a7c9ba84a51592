"""Are the tabular presets optimal in general? Every configuration on every map of the random family.

    python bench/tabular_study.py --maps tuning --n-maps 100                 # tune: map seeds 0-99
    python bench/tabular_study.py --maps report --n-maps 120 [--slip 0.1]    # report: map seeds 1000-1119

A map is `gym.make("RobotMaze-v0", random_map=[rows, cols], map_seed=k, slip=...)`, its sides drawn from k
(`family`), 4 to 10 each, its mines and 0-3 powers drawn by `envs.random_map` from k. Each configuration
(`CONFIGS`: the preset of `make_agent`, plus the overrides named there) trains on map k with agent seed k
for its preset's timesteps on the map, max(50k, 200 x n_states) env steps (`preset_timesteps`); then its
greedy policy (`predict(deterministic=True)` in every state) is valued exactly by `envs.policy_evaluation`
and compared with `envs.solve`'s V*(start), gamma 0.99.
Optimal: the gap V* - V_greedy at the start is below 1e-6 (slip 0: the exact optimum); within 1%: the gap is
at most 1% of |V*| (the slip target). `--maps tuning` reads only seeds below 1000 (maps and agents) and
refuses any other; `--maps report` only seeds 1000 and up. Runs go to `--workers` processes (default 2).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import common  # noqa: E402  (bench/, this script's folder)
from tune import parse_pairs  # noqa: E402

from experiment.stats import format_report, protocol_report  # noqa: E402

CONFIGS: dict[str, tuple[str, dict[str, Any]]] = {
    "q-learning": ("q-learning", {}),
    "sarsa": ("sarsa", {}),
    "expected-sarsa": ("expected-sarsa", {}),
    "ac-plain": ("tabular-actor-critic", {"credit": "plain"}),
    "ac-inverse": ("tabular-actor-critic", {"credit": "inverse"}),
}
GAMMA = 0.99
TOLERANCE = 1e-6


def family(seed: int) -> dict[str, Any]:
    """The env kwargs of map `seed`: sides 4-10 drawn from the seed, the rest left to the generator."""
    import numpy as np

    rows, cols = (int(x) for x in np.random.default_rng([seed, 7]).integers(4, 11, size=2))
    return {"random_map": [rows, cols], "map_seed": seed}


def map_seeds(kind: str, n_maps: int, first: int | None) -> list[int]:
    """The map seeds of a run, refusing any that belong to the other side of the tuning/report split."""
    start = (0 if kind == "tuning" else common.REPORT_SEEDS_FROM) if first is None else first
    return common.require_seeds(list(range(start, start + n_maps)), kind)


def greedy_end(base: Any, greedy: Any) -> str:
    """Where the greedy policy's most likely path from the start ends: "goal", "mine" or "loop" (never ends).

    Tells a greedy value of -100 apart: a mine next to the start and a loop of -1 steps (-1 / (1 - gamma))
    are worth the same.
    """
    s, seen = base.start_state, set()
    while s not in seen:
        seen.add(s)
        _, s2, reward, terminated = max(base.P[s][int(greedy[s])], key=lambda outcome: outcome[0])
        if terminated:
            return "goal" if reward > 0 else "mine"
        s = s2
    return "loop"


def run_one(task: dict[str, Any]) -> dict[str, Any]:
    """Train one configuration on one map and value its greedy policy exactly."""
    import gymnasium as gym
    import numpy as np

    import envs
    from agents import make_agent, preset, preset_timesteps

    env = gym.make("RobotMaze-v0", slip=task["slip"], **family(task["map_seed"]))
    base = env.unwrapped
    n_states = int(base.observation_space.n)
    v_star = float(envs.solve(env, gamma=GAMMA)[0][base.start_state])
    name, overrides = CONFIGS[task["config"]]
    agent = make_agent(name, env, seed=task["agent_seed"], **overrides, **task["overrides"])
    started = time.perf_counter()
    budget = preset_timesteps(preset(name, "RobotMaze-v0"), env)  # max(50k, 200 x n_states)
    agent.learn(round(budget * task.get("budget_scale", 1.0)))
    seconds = time.perf_counter() - started
    greedy = np.asarray(agent.predict(np.arange(n_states), deterministic=True))
    v = float(envs.policy_evaluation(env, greedy, gamma=GAMMA)[base.start_state])
    gap = v_star - v
    return {
        **task,
        "size": [base.nrow, base.ncol],
        "n_powers": base.n_powers,
        "n_states": n_states,
        "steps": agent.num_timesteps,
        "v_star": v_star,
        "v_greedy": v,
        "gap": gap,
        "end": greedy_end(base, greedy),
        "optimal": gap < TOLERANCE,
        "within_1pct": gap <= 0.01 * abs(v_star) + TOLERANCE,
        "seconds": seconds,
    }


def summarise(config: str, rows: list[dict[str, Any]], slip: float) -> list[str]:
    """One configuration's line: maps optimal (and within 1% when slipping), the gap's statistics."""
    n = len(rows)
    optimal = sum(r["optimal"] for r in rows)
    within = sum(r["within_1pct"] for r in rows)
    report = protocol_report([r["gap"] for r in rows], [r["map_seed"] for r in rows])
    cells = [config, f"{optimal}/{n} ({100 * optimal / n:.0f}%)"]
    if slip > 0:
        cells.append(f"{within}/{n} ({100 * within / n:.0f}%)")
    cells += [
        f"{report['median']:.3g}",
        f"{report['iqm']:.3g} [{report['ci95_low']:.3g}, {report['ci95_high']:.3g}]",
        f"{report['min']:.3g} - {report['max']:.3g}",
    ]
    return cells


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--maps", choices=("tuning", "report"), required=True)
    parser.add_argument("--n-maps", type=int, default=100)
    parser.add_argument("--first-map", type=int, default=None, help="first map seed (default 0 or 1000)")
    parser.add_argument("--slip", type=float, default=0.0)
    parser.add_argument("--configs", default=",".join(CONFIGS), help=f"comma-separated, from {list(CONFIGS)}")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override (tuning)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--budget-scale", type=float, default=1.0, help="diagnosis only: x the budget")
    parser.add_argument("--json", type=Path, default=None, help="write every run's row to this file")
    args = parser.parse_args(argv)
    configs = args.configs.split(",")
    unknown = [c for c in configs if c not in CONFIGS]
    if unknown:
        common.fail(f"unknown configuration {unknown[0]!r}; choose from {', '.join(CONFIGS)}")
    common.require_positive(args, "n_maps", "workers", "budget_scale")
    seeds = map_seeds(args.maps, args.n_maps, args.first_map)
    overrides = parse_pairs(args.set, "--set", many=False)
    tasks = [
        {
            "config": c,
            "map_seed": k,
            "agent_seed": k,
            "slip": args.slip,
            "overrides": overrides,
            "budget_scale": args.budget_scale,
        }
        for k in seeds
        for c in configs
    ]
    started = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        rows = list(pool.map(run_one, tasks, chunksize=4))
    elapsed = time.perf_counter() - started
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    scaled = "" if args.budget_scale == 1.0 else f" x {args.budget_scale:g} (--budget-scale)"
    headers = ["configuration", "maps optimal"] + (["within 1% of V*"] if args.slip > 0 else [])
    headers += ["median gap", "IQM gap [95% CI]", "min - max gap"]
    print(
        f"maps: seeds {seeds[0]}-{seeds[-1]} ({args.maps}), agent seed = map seed, slip {args.slip}, "
        f"gamma {GAMMA}, budget max(50k, 200 x n_states) steps{scaled}; overrides {overrides or 'none'}; "
        f"{elapsed:.0f} s"
    )
    print("| " + " | ".join(headers) + " |")
    print("|" + " --- |" * len(headers))
    for config in configs:
        mine = [r for r in rows if r["config"] == config]
        print("| " + " | ".join(summarise(config, mine, args.slip)) + " |")
    print()
    for config in configs:
        mine = [r for r in rows if r["config"] == config]
        print(f"{config}: gap {format_report(protocol_report([r['gap'] for r in mine], seeds), digits=3)}")
        bad = [r for r in mine if not (r["optimal"] if args.slip == 0 else r["within_1pct"])]
        for r in bad:
            print(
                f"    map {r['map_seed']} {r['size'][0]}x{r['size'][1]} P{r['n_powers']} "
                f"states {r['n_states']}: V* {r['v_star']:.3f}, greedy {r['v_greedy']:.3f} ({r['end']})"
            )


if __name__ == "__main__":
    main()

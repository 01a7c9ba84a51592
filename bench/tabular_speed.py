"""Q-learning's learning speed on RobotMaze-v0 as a fraction of raw env stepping (issue 3's goal: >= 0.5).

    python bench/tabular_speed.py [--steps 50000] [--repeats 5]

Each repeat is one process that times, on the same `gym.make("RobotMaze-v0")` wrappers, both
- raw stepping: `env.step(env.action_space.sample())`, resetting when an episode ends, and
- learning: `make_agent("q-learning", "RobotMaze-v0", seed=r)` (its preset) and `learn(steps)`,
in an order that alternates between repeats, so a drift in the machine's speed hits both alike. The ratio
learning/raw of each repeat is taken first and its median reported: the two rates of a ratio share a process
and a minute. Everything runs in one thread: no TensorFlow, no torch.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Any

import common

SCRIPT = Path(__file__).resolve()


def raw_rate(steps: int, seed: int) -> float:
    """Env steps per second with random actions through gym.make, resets included."""
    import gymnasium as gym

    import envs  # noqa: F401 - registers RobotMaze-v0

    env = gym.make("RobotMaze-v0")
    env.action_space.seed(seed)
    env.reset(seed=seed)
    started = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - started)


def learn_rate(steps: int, seed: int) -> tuple[float, dict[str, Any]]:
    """Env steps per second of QLearning.learn with its preset (agent construction not timed)."""
    from agents import make_agent

    agent = make_agent("q-learning", "RobotMaze-v0", seed=seed)
    started = time.perf_counter()
    agent.learn(steps)
    rate = agent.num_timesteps / (time.perf_counter() - started)
    return rate, agent.hyperparameters


def measure(steps: int, repeat: int) -> dict[str, Any]:
    """One repeat: both rates in one process, raw first on even repeats, learning first on odd ones."""
    raw_rate(1000, repeat)  # warm-up: imports, first resets
    if repeat % 2 == 0:
        raw = raw_rate(steps, repeat)
        learn, hp = learn_rate(steps, repeat)
    else:
        learn, hp = learn_rate(steps, repeat)
        raw = raw_rate(steps, repeat)
    return {"raw_steps_per_s": raw, "learn_steps_per_s": learn, "ratio": learn / raw, "hyperparameters": hp}


def run(steps: int, repeats: int, timeout: float = 600) -> list[dict[str, Any]]:
    results = []
    for r in range(repeats):
        res = common.run_worker(SCRIPT, {"task": "tabular", "steps": steps, "repeat": r}, timeout)
        common.log(
            f"tabular repeat {r}: "
            + (
                res.get("error")
                or f"ratio {res['ratio']:.3f} "
                f"(learn {res['learn_steps_per_s']:,.0f}/s, raw {res['raw_steps_per_s']:,.0f}/s)"
            )
        )
        results.append(res)
    return results


def section(results: list[dict[str, Any]], goal: float = 0.5) -> str:
    """The results.md section: a row with median (min-max) of each rate and of the ratio."""
    ok = [r for r in results if "error" not in r]
    if not ok:
        reason = results[0]["error"] if results else "not run"
        return f"## Tabular: Q-learning on RobotMaze-v0\n\nnot available: {reason}\n"
    ratio = statistics.median(r["ratio"] for r in ok)
    row = [
        common.fmt_spread([r["learn_steps_per_s"] for r in ok]),
        common.fmt_spread([r["raw_steps_per_s"] for r in ok]),
        common.fmt_spread([r["ratio"] for r in ok], 2),
        f">= {goal}",
        "met" if ratio >= goal else f"not met (gap {goal - ratio:.2f})",
    ]
    table = common.md_table(
        ["Q-learning learn (steps/s)", "raw env.step, random actions (steps/s)", "ratio", "goal", ""], [row]
    )
    return (
        "## Tabular: Q-learning on RobotMaze-v0\n\n"
        f"{ok[0]['steps']:,} steps per rate, {len(ok)} repeats (each its own process, the two rates "
        "alternating in order); QLearning with its preset, raw stepping through the same `gym.make` "
        "wrappers.\n\n"
        f"{table}\n"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(section(run(args.steps, args.repeats)))


if __name__ == "__main__":
    import sys

    if "--worker" in sys.argv:
        common.worker_main({"tabular": measure})
    else:
        main()

"""What a hand-written controller scores on MountainCarContinuous-v0's evaluation episodes (a reference).

    python bench/mcc_ceiling.py [--episodes 10000-10019 20000-20099] [--throttles 0.1,0.2,0.3,0.5,0.7,1.0]

The return is undiscounted, +100 at the flag minus 0.1 a^2 a step, so a policy that spends less energy
scores higher however long it takes (within 999 steps). Energy pumping, a = m sign(v) (pushing along the
velocity; the first push, from rest, leftwards) reaches the flag from every one of these starts at a
throttle m of 0.2 or more, not at 0.1 (the table says which). It shows how far the 93.5 that rl-zoo3's
TD3 reaches is from what the env allows on the same start states: an agent trained with gamma 0.99 is paid
to arrive soon, not to save energy. Each episode resets with its seed, as `agents.evaluate` does, so the
start states are the ones bench/suite.py (10000-10019) and bench/tune.py (20000-20099) evaluate on.
"""

from __future__ import annotations

import argparse

import common
import gymnasium as gym
import numpy as np


def pumping_return(env: gym.Env, seed: int, throttle: float) -> tuple[float, bool]:
    """The return of a = throttle * sign(v) from the start state of `seed`, and whether it got there."""
    obs, _ = env.reset(seed=seed)
    total, terminated, truncated = 0.0, False, False
    while not (terminated or truncated):
        direction = np.sign(obs[1]) if obs[1] != 0 else -1.0
        obs, reward, terminated, truncated, _ = env.step(np.array([throttle * direction], np.float32))
        total += float(reward)
    return total, terminated


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", nargs="+", default=["10000-10019", "20000-20099"], help="seed sets")
    parser.add_argument("--throttles", default="0.1,0.2,0.3,0.5,0.7,1.0", help="values of m, comma-separated")
    args = parser.parse_args()
    env = gym.make("MountainCarContinuous-v0")
    throttles = [float(m) for m in args.throttles.split(",")]
    rows = []
    for spec in args.episodes:
        seeds = common.parse_seeds(spec)
        for m in throttles:
            runs = [pumping_return(env, s, m) for s in seeds]
            returns = [r for r, _ in runs]
            reached = sum(ok for _, ok in runs)
            mean, spread = f"{np.mean(returns):.2f}", common.fmt_spread(returns, 2)
            rows.append([spec, f"{m:g}", f"{reached}/{len(runs)}", mean, spread])
    headers = ["episode seeds", "throttle m", "reached the flag", "mean return", "median (min-max)"]
    print(common.md_table(headers, rows))


if __name__ == "__main__":
    main()

"""Where a deep agent's training time goes: cProfile of `learn` on CartPole-v1, in a pinned worker process.

    python bench/profile_agent.py [--agent actor-critic] [--steps 50000] [--warmup 5000] [--tf-threads 1]

ActorCritic runs at the throughput setting (8 envs, n_steps 5), DQN with its preset. The warm-up (tracing,
first updates) is not profiled. Writes bench/out/profile_<agent>.pstats (for snakeviz or pstats) and
bench/out/profile_<agent>.txt, the top entries by own time and by cumulative time, and prints the latter.
cProfile's per-call overhead inflates small Python functions; the ranking is what to read, not the seconds.
"""

from __future__ import annotations

import argparse
import io
import pstats
import time
from pathlib import Path
from typing import Any

import common

SCRIPT = Path(__file__).resolve()


def profile(agent: str, steps: int, warmup: int, threads: int, top: int) -> dict[str, Any]:
    import cProfile

    common.pin_threads("tf", threads)
    from agents import make_agent

    extra = {"n_envs": 8, "n_steps": 5} if agent == "actor-critic" else {}
    model = make_agent(agent, "CartPole-v1", seed=0, **extra)
    model.learn(warmup)
    profiler = cProfile.Profile()
    started = time.perf_counter()
    profiler.enable()
    model.learn(steps)
    profiler.disable()
    seconds = time.perf_counter() - started
    stats_path = common.OUT / f"profile_{agent}.pstats"
    profiler.dump_stats(stats_path)
    text = io.StringIO()
    text.write(
        f"{agent}: {steps:,} steps in {seconds:.1f} s under cProfile ({steps / seconds:,.0f} steps/s)\n"
    )
    text.write(f"hyperparameters: {model.hyperparameters}\n")
    for order in ("tottime", "cumulative"):
        text.write(f"\n==== top {top} by {order} ====\n")
        pstats.Stats(profiler, stream=text).strip_dirs().sort_stats(order).print_stats(top)
    (common.OUT / f"profile_{agent}.txt").write_text(text.getvalue())
    return {"seconds": seconds, "report": str(common.OUT / f"profile_{agent}.txt")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agent", default="actor-critic", choices=["actor-critic", "dqn"])
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--warmup", type=int, default=5000)
    parser.add_argument("--tf-threads", type=int, default=1)
    parser.add_argument("--top", type=int, default=30)
    args = parser.parse_args()
    common.OUT.mkdir(exist_ok=True)
    task = {"task": "profile", "agent": args.agent, "steps": args.steps, "warmup": args.warmup}
    res = common.run_worker(SCRIPT, {**task, "threads": args.tf_threads, "top": args.top}, 3600)
    if "error" in res:
        raise SystemExit(f"profiling failed: {res['error']}")
    print(Path(res["report"]).read_text())


if __name__ == "__main__":
    import sys

    if "--worker" in sys.argv:
        common.worker_main({"profile": profile})
    else:
        main()

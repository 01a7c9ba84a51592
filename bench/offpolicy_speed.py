"""Env steps per second of our DDPG/TD3 and SB3's, training with one gradient step per env step (issue 14).

    python bench/offpolicy_speed.py [--algos td3,ddpg] [--env Pendulum-v1] [--steps 1500] [--repeats 3]
                                    [--variants float32,mixed_bfloat16,float32-xla] [--no-sb3]

Each measurement is its own process (bench/common.py), TensorFlow and torch pinned to 1 thread: build the
agent with rl-zoo3's hyperparameters for the env (ours: the preset with `learning_starts` 500; SB3: zoo.py's
model, learning_starts 500), train 600 steps (past learning_starts: the update is traced and has run), then
time `steps` more env steps, every one followed by one update. Ours and SB3's alternate, so a machine whose
load changes affects both alike; the table gives each variant's median steps/s and its ratio to SB3's, in
wall-clock seconds and in CPU seconds of the process (steadier than the wall clock on a loaded machine).
Variants of ours: the preset as it is, `dtype_policy` mixed_bfloat16, and `-xla` (the update compiled with
jit_compile=True, by a subclass here: not an option of the agents).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from typing import Any

import common

WARMUP, LEARNING_STARTS = 600, 500


def ours(algo: str, env: str, steps: int, variant: str, threads: int = 1) -> dict[str, Any]:
    common.pin_threads("tf", threads)
    import tensorflow as tf

    from agents import make_agent

    dtype_policy, _, xla = variant.partition("-")
    agent = make_agent(
        algo, env, seed=0, learning_starts=LEARNING_STARTS, buffer_size=100_000, dtype_policy=dtype_policy
    )
    if xla:
        update = agent._update
        agent._update = tf.function(
            update.python_function, input_signature=update.input_signature, jit_compile=True
        )
        agent._concrete_update = None
    agent.learn(WARMUP)
    started, cpu = time.perf_counter(), time.process_time()
    agent.learn(steps)
    seconds, cpu = time.perf_counter() - started, time.process_time() - cpu
    numpy_acting = agent._acting.in_numpy
    return {"steps_per_s": steps / seconds, "cpu_steps_per_s": steps / cpu, "in_numpy": numpy_acting}


def sb3(algo: str, env: str, steps: int, threads: int = 1) -> dict[str, Any]:
    pinned = common.pin_threads("torch", threads)
    import zoo

    zoo.import_sb3()
    model, _ = zoo.sb3_model(algo, env, seed=0)
    model.learning_starts = LEARNING_STARTS
    model.learn(WARMUP)
    started, cpu = time.perf_counter(), time.process_time()
    model.learn(steps, reset_num_timesteps=False)
    seconds, cpu = time.perf_counter() - started, time.process_time() - cpu
    return {"steps_per_s": steps / seconds, "cpu_steps_per_s": steps / cpu, **pinned}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", default="td3,ddpg")
    parser.add_argument("--env", default="Pendulum-v1")
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--variants", default="float32,mixed_bfloat16,float32-xla")
    parser.add_argument("--no-sb3", action="store_true")
    args = parser.parse_args()
    common.stop_children_with_me()
    sides = [("ours", v) for v in args.variants.split(",")] + ([] if args.no_sb3 else [("sb3", "")])
    results: dict[tuple[str, str, str], list[float]] = {}
    cpu_results: dict[tuple[str, str, str], list[float]] = {}
    for algo in args.algos.split(","):
        for repeat in range(args.repeats):
            for side, variant in sides:
                task = dict(task=side, algo=algo, env=args.env, steps=args.steps, threads=1)
                if side == "ours":
                    task["variant"] = variant
                result = common.run_worker(common.BENCH / "offpolicy_speed.py", task, timeout=3600)
                label = f"{algo} {side} {variant}".strip()
                if "error" in result:
                    common.log(f"{label} (repeat {repeat}): {result['error']}")
                    continue
                results.setdefault((algo, side, variant), []).append(result["steps_per_s"])
                cpu_results.setdefault((algo, side, variant), []).append(result["cpu_steps_per_s"])
                common.log(
                    f"{label} (repeat {repeat}): {result['steps_per_s']:.1f} steps/s, "
                    f"{result['cpu_steps_per_s']:.1f} per CPU second"
                )
    rows = []
    for key in results:
        algo, side, variant = key
        label = "SB3" if side == "sb3" else f"ours ({variant})"
        row = [algo, label]
        for table in (results, cpu_results):
            median, reference = statistics.median(table[key]), table.get((algo, "sb3", ""))
            ratio = statistics.median(reference) / median if reference else float("nan")
            row += [f"{median:.1f}", ", ".join(f"{v:.0f}" for v in table[key]), f"{ratio:.2f}"]
        rows.append(row)
    headers = ["algo", "side", "steps/s (median)", "runs", "seconds vs SB3"]
    headers += ["steps per CPU s (median)", "runs", "CPU seconds vs SB3"]
    print(f"\n{args.env}, {args.steps} timed steps per run, 1 thread, load average {os.getloadavg()[0]:.1f}")
    print(common.md_table(headers, rows))


if __name__ == "__main__":
    if "--worker" in sys.argv:
        common.worker_main({"ours": ours, "sb3": sb3})
    else:
        main()

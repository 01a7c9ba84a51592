"""Env steps per second of our DDPG/TD3 and SB3's, training with one gradient step per env step (issue 14).

    python bench/offpolicy_speed.py [--algos td3,ddpg] [--env Pendulum-v1] [--steps 1500] [--repeats 3]
                                    [--variants float32,mixed_bfloat16,float32-xla] [--no-sb3] [--floor]
                                    [--seed 0] [--sb3-preset-net] [--set batch_size=128]

Each measurement is its own process (bench/common.py), TensorFlow and torch pinned to 1 thread: build the
agent with rl-zoo3's hyperparameters for the env (ours: the preset with `learning_starts` 500; SB3: zoo.py's
model, learning_starts 500), train 600 steps (past learning_starts: the update is traced and has run), then
time `steps` more env steps, every one followed by one update. Ours and SB3's alternate, so a machine whose
load changes affects both alike; the table gives each variant's median steps/s and its ratio to SB3's, in
wall-clock seconds and in CPU seconds of the process (steadier than the wall clock on a loaded machine).
Variants of ours: the preset as it is, `dtype_policy` mixed_bfloat16, and `-xla` (the update compiled with
jit_compile=True, by a subclass here: not an option of the agents).

`--floor` also times our float32 update call alone (its own process, a fixed batch of replayed
transitions) at batch sizes 16, 64 and 256, and fits ms = fixed + rows x per-row: `fixed` is what a call
costs whatever its size (op dispatch, control flow, the Adam and Polyak steps), `per_row` x 256 the
arithmetic that grows with the batch. The table sets that arithmetic against SB3's whole env step: no
overhead cut can take our step below it.

`--set KEY=VALUE` (repeatable) changes our preset in every variant of ours, so a candidate's speed is set
against SB3's in one run (bench/tuning_td3.md, Rule L3: where the host's speed drifts, a bar set against
another hour's SB3 figure is unsound).

`--sb3-preset-net` adds a side: SB3 with our preset's hidden layers as its `net_arch` (rl-zoo3's own
hyperparameters otherwise), to show how much of a ratio is the preset's network and how much our code.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from typing import Any

import common
import tune

WARMUP, LEARNING_STARTS = 600, 500
REPLAY = {"learning_starts": LEARNING_STARTS, "buffer_size": 100_000}
"""The benchmark's replay settings for our agents (so `--set` may not change them)."""
FLOOR_BATCHES = (16, 64, 256)
"""--floor's batch sizes; the last is rl-zoo3's (and the presets') batch, where the arithmetic is reported."""


def _our_agent(algo: str, env: str, seed: int, dtype_policy: str, **overrides: Any) -> Any:
    """The preset for `env` with the benchmark's replay settings (learning starts after 500 steps)."""
    from agents import make_agent

    return make_agent(algo, env, seed=seed, dtype_policy=dtype_policy, **REPLAY, **overrides)


def ours(
    algo: str, env: str, steps: int, variant: str, seed: int = 0, threads: int = 1,
    overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:  # fmt: skip
    common.pin_threads("tf", threads)
    import tensorflow as tf

    from agents.deep import graph_calls

    dtype_policy, _, xla = variant.partition("-")
    agent = _our_agent(algo, env, seed, dtype_policy, **(overrides or {}))
    if xla:
        update = agent._update
        agent._update = tf.function(
            update.python_function, input_signature=update.input_signature, jit_compile=True
        )
        agent._run_update = graph_calls.concrete(agent._update)
    agent.learn(WARMUP)
    started, cpu = time.perf_counter(), time.process_time()
    agent.learn(steps)
    seconds, cpu = time.perf_counter() - started, time.process_time() - cpu
    numpy_acting = agent._acting.in_numpy
    return {"steps_per_s": steps / seconds, "cpu_steps_per_s": steps / cpu, "in_numpy": numpy_acting}


def floor(algo: str, env: str, seed: int = 0, calls: int = 200, threads: int = 1) -> dict[str, Any]:
    """Milliseconds of one float32 update call at each of FLOOR_BATCHES, and the line through them."""
    common.pin_threads("tf", threads)
    import numpy as np

    ms = {}
    for rows in FLOOR_BATCHES:
        agent = _our_agent(algo, env, seed, "float32", batch_size=rows)
        agent.learn(WARMUP)  # real transitions in the buffer; the update traced and run
        buffer, shape = agent.replay_buffer, (agent.config.gradient_steps, rows)
        batch = buffer.gather(buffer.sample_indices(shape, agent.rng))
        for _ in range(20):
            agent._update_block(batch)
        started = time.perf_counter()
        for _ in range(calls):
            agent._update_block(batch)
        ms[rows] = (time.perf_counter() - started) / calls * 1e3
    per_row, fixed = np.polyfit(list(ms), list(ms.values()), 1)
    return {"update_ms": {str(k): v for k, v in ms.items()}, "fixed_ms": fixed, "per_row_ms": per_row}


def sb3(
    algo: str, env: str, steps: int, seed: int = 0, threads: int = 1, preset_net: bool = False
) -> dict[str, Any]:
    """SB3 with rl-zoo3's hyperparameters; with `preset_net`, our preset's hidden layers as its net_arch."""
    pinned = common.pin_threads("torch", threads)
    import zoo

    from agents.registry import preset  # the preset file only: this process does not import TensorFlow

    zoo.import_sb3()
    net_arch = list(preset(algo, env)["hyperparameters"]["hidden"]) if preset_net else None
    model, _ = zoo.sb3_model(algo, env, seed=seed, net_arch=net_arch)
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
    parser.add_argument("--floor", action="store_true", help="also time our update alone at 3 batch sizes")
    parser.add_argument("--seed", type=int, default=0, help="the agents' seed (both sides)")
    parser.add_argument("--sb3-preset-net", action="store_true", help="also SB3 with our preset's net_arch")
    parser.add_argument("--set", action="append", default=[], help="KEY=VALUE for ours' preset (repeatable)")
    args = parser.parse_args()
    overrides = tune.parse_pairs(args.set, "--set", False)
    fixed = sorted({"dtype_policy", *REPLAY} & set(overrides))
    if fixed:
        names = ", ".join(fixed)
        common.fail(f"--set cannot change {names} (the benchmark fixes those; dtypes: --variants)")
    common.stop_children_with_me()
    sides = [("ours", v) for v in args.variants.split(",")] + ([] if args.no_sb3 else [("sb3", "")])
    if args.sb3_preset_net:
        sides.append(("sb3", "preset-net"))
    results: dict[tuple[str, str, str], list[float]] = {}
    cpu_results: dict[tuple[str, str, str], list[float]] = {}
    for algo in args.algos.split(","):
        for repeat in range(args.repeats):
            for side, variant in sides:
                task = dict(task=side, algo=algo, env=args.env, steps=args.steps, seed=args.seed, threads=1)
                if side == "ours":
                    task.update(variant=variant, overrides=overrides)
                elif variant:
                    task["preset_net"] = True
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
        label = f"ours ({variant})" if side == "ours" else "SB3 (our preset's net)" if variant else "SB3"
        row = [algo, label]
        for table in (results, cpu_results):
            median, reference = statistics.median(table[key]), table.get((algo, "sb3", ""))
            ratio = statistics.median(reference) / median if reference else float("nan")
            row += [f"{median:.1f}", ", ".join(f"{v:.0f}" for v in table[key]), f"{ratio:.2f}"]
        rows.append(row)
    headers = ["algo", "side", "steps/s (median)", "runs", "seconds vs SB3"]
    headers += ["steps per CPU s (median)", "runs", "CPU seconds vs SB3"]
    changed = f", ours with {json.dumps(overrides)}" if overrides else ""
    load = os.getloadavg()[0]
    print(f"\n{args.env}, {args.steps} timed steps per run, 1 thread{changed}, load average {load:.1f}")
    print(common.md_table(headers, rows))
    if args.floor:
        print_floor(args.algos.split(","), args.env, args.seed, results)


def print_floor(
    algos: list[str], env: str, seed: int, results: dict[tuple[str, str, str], list[float]]
) -> None:
    """Our update's fixed and batch-size costs against SB3's env step, at rl-zoo3's batch."""
    rows, batch = [], FLOOR_BATCHES[-1]
    for algo in algos:
        task = dict(task="floor", algo=algo, env=env, seed=seed)
        res = common.run_worker(common.BENCH / "offpolicy_speed.py", task, timeout=3600)
        if "error" in res:
            common.log(f"{algo} floor: {res['error']}")
            continue
        sb3_steps = results.get((algo, "sb3", ""))
        sb3_ms = 1e3 / statistics.median(sb3_steps) if sb3_steps else float("nan")
        arithmetic = res["per_row_ms"] * batch
        update_ms = [f"{res['update_ms'][str(b)]:.2f}" for b in FLOOR_BATCHES]
        figures = [res["fixed_ms"], arithmetic, sb3_ms, arithmetic / sb3_ms]
        rows.append([algo, *update_ms, *(f"{x:.2f}" for x in figures)])
    headers = ["algo", *(f"update ms, batch {b}" for b in FLOOR_BATCHES), "fixed ms"]
    headers += [f"arithmetic ms (batch {batch})"]
    headers += ["SB3 ms a step", "arithmetic / SB3 step"]
    print("\nOur float32 update call alone, ms = fixed + rows x per-row (a straight-line fit):")
    print(common.md_table(headers, rows))


if __name__ == "__main__":
    if "--worker" in sys.argv:
        common.worker_main({"ours": ours, "sb3": sb3, "floor": floor})
    else:
        main()

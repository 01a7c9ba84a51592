"""Where an ActorCritic CartPole run's seconds go: the fixed cost's phases and the steady cost per update.

    python bench/startup_phases.py [--repeats 3] [--steps 10000] [--jit]

Each repeat is its own process (imports before the clock, TensorFlow on 1 thread, the CartPole-v1 preset,
seed 1000). It times TensorFlow's first op (device discovery, not ours), building the actor and the critic,
the optimisers and the fast actor (FastForward, with its numeric check), tracing the update, its first
call, a steady update call, one vector step without an update, and learn(steps). `--jit` traces the update
with XLA (`jit_compile=True`) instead, to compare. Prints one line per repeat and the medians.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import common

SCRIPT = Path(__file__).resolve()


def _timed(phases: dict[str, float], label: str, fn: Callable) -> Callable:
    """`fn`, adding its seconds to phases[label] at every call (a method replaced on its class)."""

    def timed(*args: Any, **kwargs: Any) -> Any:
        with _clock(phases, label):
            return fn(*args, **kwargs)

    return timed


@contextmanager
def _clock(phases: dict[str, float], label: str, per: float = 1.0) -> Iterator[None]:
    """Add the seconds of the block, divided by `per`, to phases[label]."""
    started = time.perf_counter()
    try:
        yield
    finally:
        phases[label] = phases.get(label, 0.0) + (time.perf_counter() - started) / per


def phases(steps: int, jit: bool, threads: int) -> dict[str, float]:
    common.pin_threads("tf", threads)
    import tensorflow as tf

    from agents import make_agent
    from agents.deep import actor_critic, fast_forward, graph_calls

    out: dict[str, float] = {}
    cls, ff = actor_critic.ActorCritic, fast_forward.FastForward
    for name in ("build_actor", "build_critic", "_compile"):
        setattr(cls, name, _timed(out, name, getattr(cls, name)))
    ff.__init__ = _timed(out, "fast_forward", ff.__init__)
    ff._matches = _timed(out, "fast_forward_check", ff._matches)
    with _clock(out, "tf_first_op"):
        tf.zeros(1)
    with _clock(out, "construction"):
        model = make_agent("actor-critic", "CartPole-v1", seed=1000)
    if jit:
        signature = model._update.input_signature
        model._update = tf.function(
            model._update_step, input_signature=signature, autograph=False, jit_compile=True
        )
    with _clock(out, "trace"):
        model._update_graph = graph_calls.without_grappler(model._update.get_concrete_function())
    with _clock(out, "first_rollout_and_call"):
        model.learn(model.config.n_steps * model.config.n_envs)  # one rollout and the update's first call
    r = model.rollout
    batch = [tf.constant(x) for x in (r.obs, r.next_obs, r.actions, r.rewards, r.terminated, r.done)]
    for _ in range(20):
        model._update_graph(*batch)
    with _clock(out, "update_call_ms", per=200 / 1e3):
        for _ in range(200):
            model._update_graph(*batch)
    with _clock(out, "learn_from_rollout_ms", per=200 / 1e3):
        for _ in range(200):
            model._learn_from_rollout()  # the call, its inputs and outputs, the fast actor's refresh
    with _clock(out, "vector_step_us", per=1000 / 1e6):
        for _ in range(1000):
            actions = model._act_numpy(model.runner.obs, model.rng, None)
            model.runner.step(model._env_actions(actions))
    with _clock(out, f"learn_{steps}"):
        model.learn(steps)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--jit", action="store_true")
    args = parser.parse_args()
    task = {"task": "phases", "steps": args.steps, "jit": args.jit, "threads": 1}
    runs = []
    for r in range(args.repeats):
        res = common.run_worker(SCRIPT, task, 600)
        if "error" in res:
            raise SystemExit(f"repeat {r} failed: {res['error']}")
        runs.append(res)
        keys = [k for k, v in res.items() if isinstance(v, float)]
        print(f"repeat {r}: " + ", ".join(f"{k} {res[k]:.3f}" for k in keys), flush=True)
    print("median: " + ", ".join(f"{k} {statistics.median(run[k] for run in runs):.3f}" for k in keys))


if __name__ == "__main__":
    import sys

    if "--worker" in sys.argv:
        common.worker_main({"phases": phases})
    else:
        main()

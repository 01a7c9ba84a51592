"""keras-actor-critic against Stable-Baselines3 on CartPole-v1: time and steps to solve, and throughput.

    python bench/vs_sb3.py [--seeds-ac 5] [--seeds-dqn 3] [--only ac,dqn,throughput,tabular,threads]
                           [--tf-threads 1] [--quick] [--tag NAME] [--report bench/out/results.json]

Solved: mean greedy return >= 475 over 20 episodes, evaluated every 5,000 env steps. Training seconds run from
just before the agent (or model, with its envs) is built to the evaluation that solved; every evaluation is
paused out, start-up and graph tracing count. Imports of the frameworks do not count (they are done first).
- Ours: `make_agent(name, "CartPole-v1", seed=s)` (the preset), `learn(5000)` in chunks.
- SB3's A2C with rl-zoo3's CartPole-v1 hyperparameters (8 envs, ent_coef 0, else SB3's defaults) and SB3's DQN
  with rl-zoo3's. SB3 trains in ONE learn(cap) call with a callback that evaluates at the start of the first
  rollout at or past each multiple of 5,000 steps, i.e. after the update of the steps taken so far, as our
  learn(5000) leaves ours. One call keeps SB3's per-call set-up out, and keeps rl-zoo3's DQN exploration
  schedule: rl-zoo3 decays epsilon over exploration_fraction 0.16 of its n_timesteps 5e4 = 8,000 steps, so we
  pass exploration_fraction = 8,000 / cap, the same schedule step for step.
- Both sides are evaluated by the same function (`agents.evaluate`) on the same 20 episode seeds.
Each run is its own process (see common.py); ours and theirs alternate seed by seed. Writes
bench/out/results.json (raw), bench/results.md and bench/learning_curves.png; with --tag NAME (--quick:
"quick") bench/out/results_NAME.json, .md and learning_curves_NAME.png instead, leaving the published ones.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import common
import report
import tabular_speed

SCRIPT = Path(__file__).resolve()
ENV = "CartPole-v1"
SOLVED = 475.0
EVAL_SEED = 10_000
RL_ZOO_DQN = dict(
    learning_rate=2.3e-3, batch_size=64, buffer_size=100_000, learning_starts=1000, gamma=0.99,
    target_update_interval=10, train_freq=256, gradient_steps=128, exploration_final_eps=0.04,
    policy_kwargs=dict(net_arch=[256, 256]),
)  # fmt: skip
RL_ZOO_DQN_DECAY_STEPS = int(0.16 * 5e4)
"""rl-zoo3's dqn.yml CartPole-v1: exploration_fraction 0.16 of n_timesteps 5e4."""


# ---- the workers (each runs in its own process) ------------------------------------------------------


def solve_ours(agent: str, seed: int, cap: int, every: int, episodes: int, threads: int) -> dict[str, Any]:
    """Our agent with its preset, trained in chunks of `every` steps until solved or `cap`."""
    pinned = common.pin_threads("tf", threads)
    import gymnasium as gym

    import agents
    from agents import evaluate, make_agent

    agents.agent_class(agent)  # imports its module (and Keras) before the clock starts
    clock, curve, eval_env, eval_seconds = common.Stopwatch(), [], gym.make(ENV), 0.0
    clock.start()
    model = make_agent(agent, ENV, seed=seed)
    while True:
        model.learn(every)
        clock.stop()
        started = time.perf_counter()
        mean = statistics.fmean(evaluate(model, eval_env, episodes, seed=EVAL_SEED))
        eval_seconds += time.perf_counter() - started
        curve.append((clock.total, model.num_timesteps, mean))
        if mean >= SOLVED or model.num_timesteps >= cap:
            break
        clock.start()
    return _solved(curve, cap, pinned, eval_seconds, hyperparameters=model.hyperparameters)


def solve_sb3(agent: str, seed: int, cap: int, every: int, episodes: int, threads: int) -> dict[str, Any]:
    """SB3's A2C or DQN with rl-zoo3's hyperparameters, one learn(cap) call paused for evaluation."""
    pinned = common.pin_threads("torch", threads)
    import gymnasium as gym
    from stable_baselines3 import A2C, DQN
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    from agents import evaluate

    clock, curve, eval_env, eval_seconds = common.Stopwatch(), [], gym.make(ENV), [0.0]

    class Greedy:
        """SB3's model behind our evaluate(): predict(obs, deterministic) -> action."""

        def predict(self, obs: Any, deterministic: bool = True) -> Any:
            return model.predict(obs, deterministic=deterministic)[0]

    def evaluation() -> float:
        clock.stop()
        started = time.perf_counter()
        mean = statistics.fmean(evaluate(Greedy(), eval_env, episodes, seed=EVAL_SEED))  # type: ignore[arg-type]
        eval_seconds[0] += time.perf_counter() - started
        curve.append((clock.total, model.num_timesteps, mean))
        return mean

    class PauseToEvaluate(BaseCallback):
        """Evaluates between rollouts (after the update of every step taken so far), clock paused."""

        def __init__(self) -> None:
            super().__init__()
            self.next_eval, self.solved = every, False

        def _on_rollout_start(self) -> None:
            if model.num_timesteps >= self.next_eval:
                self.solved = evaluation() >= SOLVED
                self.next_eval += every
                clock.start()

        def _on_step(self) -> bool:
            return not self.solved

    clock.start()
    if agent == "a2c":
        model = A2C(
            "MlpPolicy", make_vec_env(ENV, n_envs=8, seed=seed), ent_coef=0.0, seed=seed, device="cpu"
        )
    else:
        venv = make_vec_env(ENV, n_envs=1, seed=seed)
        fraction = RL_ZOO_DQN_DECAY_STEPS / cap
        model = DQN("MlpPolicy", venv, exploration_fraction=fraction, seed=seed, device="cpu", **RL_ZOO_DQN)
    callback = PauseToEvaluate()
    model.learn(cap, callback=callback)
    clock.stop()
    if not callback.solved and (not curve or curve[-1][1] < model.num_timesteps):
        evaluation()  # the cap reached between two evaluations: judge the final policy too
    return _solved(curve, cap, pinned, eval_seconds[0])


def _solved(curve: list, cap: int, pinned: dict, eval_seconds: float, **extra: Any) -> dict[str, Any]:
    hit = next((point for point in curve if point[2] >= SOLVED), None)
    return {
        "solved": hit is not None,
        "seconds": hit[0] if hit else None,
        "steps": hit[1] if hit else None,
        "final_seconds": curve[-1][0],
        "final_steps": curve[-1][1],
        "curve": curve,
        "eval_seconds": eval_seconds,
        "cap": cap,
        **pinned,
        **extra,
    }


def throughput(side: str, steps: int, warmup: int, seed: int, threads: int) -> dict[str, Any]:
    """Training env steps per second at 8 envs, n_steps 5, after a warm-up (tracing, first updates)."""
    if side == "ours":
        pinned = common.pin_threads("tf", threads)
        import gymnasium as gym

        from agents import make_agent

        model = make_agent("actor-critic", ENV, seed=seed, n_envs=8, n_steps=5)
        model.learn(warmup)
        start_steps, started = model.num_timesteps, time.perf_counter()
        model.learn(steps)
        rate = (model.num_timesteps - start_steps) / (time.perf_counter() - started)
        vec = sorted(type(v).__name__ for v in _attributes(model, 2) if isinstance(v, gym.vector.VectorEnv))
        return {"steps_per_s": rate, "vector_env": vec, "hyperparameters": model.hyperparameters, **pinned}
    pinned = common.pin_threads("torch", threads)
    from stable_baselines3 import A2C
    from stable_baselines3.common.env_util import make_vec_env

    model = A2C("MlpPolicy", make_vec_env(ENV, n_envs=8, seed=seed), ent_coef=0.0, seed=seed, device="cpu")
    model.learn(warmup)
    start_steps, started = model.num_timesteps, time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    rate = (model.num_timesteps - start_steps) / (time.perf_counter() - started)
    return {"steps_per_s": rate, **pinned}


def _attributes(obj: Any, depth: int) -> list[Any]:
    """The attribute values of `obj` and of theirs, `depth` levels down (to find the vector env in use)."""
    found = list(getattr(obj, "__dict__", {}).values())
    return found + [v for child in found for v in _attributes(child, depth - 1)] if depth > 1 else found


def raw_stepping(kind: str, steps: int, seed: int) -> dict[str, Any]:
    """Env steps per second of 8 CartPole envs with random actions: the ceiling of any 8-env learner."""
    import gymnasium as gym

    if kind == "sb3-dummy":
        from stable_baselines3.common.env_util import make_vec_env

        venv = make_vec_env(ENV, n_envs=8, seed=seed)
        venv.reset()
        sample = lambda: [venv.action_space.sample() for _ in range(8)]  # noqa: E731
        step = venv.step
    else:
        mode = {"gym-sync": "sync", "gym-native": "vector_entry_point"}[kind]
        venv = gym.make_vec(ENV, num_envs=8, vectorization_mode=mode)
        venv.reset(seed=seed)
        sample, step = venv.action_space.sample, venv.step
    for _ in range(500):
        step(sample())
    started = time.perf_counter()
    for _ in range(steps // 8):
        step(sample())
    return {"steps_per_s": (steps // 8) * 8 / (time.perf_counter() - started)}


TASKS = {"solve_ours": solve_ours, "solve_sb3": solve_sb3, "throughput": throughput, "raw": raw_stepping}


# ---- the parent: what runs in which order ------------------------------------------------------------


def run(args: argparse.Namespace) -> dict[str, Any]:
    q = args.quick
    every, episodes = (1000, 3) if q else (5000, 20)
    results: dict[str, Any] = {
        "machine": common.machine(),
        "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        "command": " ".join(["python bench/vs_sb3.py", *sys.argv[1:]]),
        "every": every,
        "episodes": episodes,
    }
    out = common.OUT / f"results{_suffix(args.tag)}.json"
    only = set(args.only.split(","))

    def go(section: str, task: dict[str, Any], timeout: float = 3600) -> None:
        res = common.run_worker(SCRIPT, task, timeout)
        results.setdefault(section, []).append(res)
        common.save_json(out, results)
        shown = {k: v for k, v in res.items() if k not in ("curve", "hyperparameters", "task")}
        common.log(f"{section}: {shown}")

    threads = {"ours": args.tf_threads, "sb3": args.torch_threads}
    comparisons = [("ac", "actor-critic", "a2c", args.seeds_ac, 10_000 if q else 100_000),
                   ("dqn", "dqn", "dqn", args.seeds_dqn, 3000 if q else 150_000)]  # fmt: skip
    for section, ours, theirs, n_seeds, cap in comparisons:
        if section not in only:
            continue
        for seed in range(n_seeds):
            for task, side, agent in (("solve_ours", "ours", ours), ("solve_sb3", "sb3", theirs)):
                labels = {"task": task, "side": side, "agent": agent, "threads": threads[side]}
                go(section, {**labels, "seed": seed, "cap": cap, "every": every, "episodes": episodes})
    steps, warmup, repeats = (5000, 1000, 1) if q else (50_000, 5000, 3)
    if "throughput" in only:
        for r in range(repeats):
            for side in ("ours", "sb3"):
                task = dict(task="throughput", side=side, steps=steps, warmup=warmup, seed=r)
                go("throughput", {**task, "threads": threads[side]})
            for kind in ("gym-sync", "gym-native", "sb3-dummy"):
                go("throughput", {"task": "raw", "side": kind, "kind": kind, "steps": steps, "seed": r})
    if "threads" in only:  # which thread count suits each side: throughput at 1 and at 2 threads
        for r in range(repeats):
            for side in ("ours", "sb3"):
                for k in (1, 2):
                    task = dict(task="throughput", side=side, steps=steps, warmup=warmup, seed=r)
                    go("threads", {**task, "threads": k})
    if "tabular" in only:
        results["tabular"] = tabular_speed.run(5000 if q else 50_000, 1 if q else 5)
    common.save_json(out, results)
    return results


def _suffix(tag: str) -> str:
    return f"_{tag}" if tag else ""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds-ac", type=int, default=5, help="seeds of ActorCritic vs A2C (default 5)")
    parser.add_argument("--seeds-dqn", type=int, default=3, help="seeds of DQN vs SB3 DQN (default 3)")
    parser.add_argument(
        "--only", default="ac,dqn,throughput,tabular,threads", help="comma-separated sections"
    )
    parser.add_argument("--tf-threads", type=int, default=1, help="TensorFlow intra- and inter-op threads")
    parser.add_argument("--torch-threads", type=int, default=1, help="torch intra- and inter-op threads")
    parser.add_argument(
        "--quick", action="store_true", help="tiny caps and 1 seed: a smoke test of the harness"
    )
    parser.add_argument(
        "--report", type=Path, help="only rewrite results.md and the figure from this results.json"
    )
    parser.add_argument(
        "--tag", default="", help="write bench/out/results_TAG.* (a side run), not bench/results.*"
    )
    parser.add_argument("--notes", type=Path, help="a markdown file appended to results.md as its Notes")
    args = parser.parse_args()
    if args.quick:
        args.seeds_ac, args.seeds_dqn = min(args.seeds_ac, 1), min(args.seeds_dqn, 1)
        args.tag = args.tag or "quick"
    results = common.load_json(args.report) if args.report else run(args)
    tag = results["args"].get("tag") or ("quick" if results["args"]["quick"] else "")
    folder, suffix = (common.OUT, _suffix(tag)) if tag else (common.BENCH, "")
    text = report.markdown(results, args.notes.read_text() if args.notes else "")
    (folder / f"results{suffix}.md").write_text(text)
    report.figure(results, folder / f"learning_curves{suffix}.png")
    print(text)


if __name__ == "__main__":
    if "--worker" in sys.argv:
        common.worker_main(TASKS)
    else:
        main()

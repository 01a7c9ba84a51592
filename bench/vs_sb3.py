"""keras-actor-critic against Stable-Baselines3 on CartPole-v1: steps and seconds to solve, start-up, speed.

    python bench/vs_sb3.py [--seeds 1000-1019] [--only ac,dqn,startup,throughput,tabular,threads]
                           [--every 2500] [--baseline /tmp/old] [--parallel 1] [--quick] [--tag NAME]
                           [--report bench/out/results.json] [--notes FILE]

- ac: ActorCritic (`make_agent("actor-critic", "CartPole-v1", seed=s)`, its preset) against SB3's A2C with
  rl-zoo3's hyperparameters; dqn: our DQN (its preset) against SB3's DQN with rl-zoo3's (bench/zoo.py).
  Every report seed (default 1000-1019, 20 seeds) trains each side in its own process (bench/workers.py),
  ours and SB3's alternating seed by seed. Solved: the mean greedy return over 20 episodes (episode seeds
  10000-10019, `agents.evaluate` for both sides) >= 475, evaluated every `--every` env steps (2,500), the
  same schedule for both. Training seconds count construction and graph tracing, not framework imports or
  evaluation. Reported: solved count, median, IQM [95% bootstrap CI] and min-max of steps and seconds to
  solve, the ratios of the medians, every seed by name.
- startup: our fixed cost apart: construction, then the first learn() that contains one update (tracing
  included), then a second learn() of the same size, against SB3 alike, in fresh processes.
- throughput: training env steps/s at 8 envs, n_steps 5 (ours vs SB3's A2C), after a warm-up, with raw
  vector-env stepping as the ceiling. `--baseline PATH` (a checkout of another commit, e.g.
  `git worktree add /tmp/old 67f55de`) also runs our throughput worker with PATH as PYTHONPATH, in the same
  run, alternating with the current tree: new against old in one run.
- tabular, threads: Q-learning against raw env stepping on RobotMaze-v0; throughput at 1 and 2 threads.
Writes bench/out/results.json (raw), bench/results.md and bench/learning_curves.png; with --tag NAME
(--quick: "quick") bench/out/results_NAME.* instead, leaving the published ones.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import common
import report
import tabular_speed
import workers

SCRIPT = Path(__file__).resolve()
WORKER = Path(workers.__file__).resolve()
ENV = "CartPole-v1"
SOLVED = 475.0
EVAL_SEED = 10_000
COMPARISONS = {"ac": ("actor-critic", "a2c", 100_000), "dqn": ("dqn", "dqn", 150_000)}
"""section: (our agent, SB3's algorithm, the cap in env steps for both)."""


# ---- the workers of this file (each runs in its own process) -----------------------------------------


def startup(side: str, agent: str, seed: int, threads: int) -> dict[str, Any]:
    """Seconds to build, to run the first learn() holding one update, and to run a second one like it.

    A2C: each learn() is one rollout (n_envs x n_steps steps) and its update. DQN: a learn() of the steps
    before learning starts (rounded down to train_freq, so no update yet) first; then each learn() is
    train_freq steps ending in one update block.
    """
    if side == "sb3":
        pinned = common.pin_threads("torch", threads)
        import zoo

        zoo.import_sb3()  # every import before the clock, as in the solve runs
        started = time.perf_counter()
        model, _ = zoo.sb3_model(agent, ENV, seed)
        a2c = agent == "a2c"
        chunk = model.n_envs * model.n_steps if a2c else model.train_freq.frequency
        starts = 0 if a2c else model.learning_starts
        learn = lambda n: model.learn(n, reset_num_timesteps=False)  # noqa: E731
    else:
        pinned = common.pin_threads("tf", threads)
        import agents
        from agents import make_agent

        getattr(agents, workers.CLASSES[agent])
        started = time.perf_counter()
        model = make_agent(agent, ENV, seed=seed)
        hp, a2c = model.hyperparameters, agent == "actor-critic"
        chunk = hp["n_envs"] * hp["n_steps"] if a2c else hp["train_freq"]
        starts = 0 if a2c else hp["learning_starts"]
        learn = model.learn
    built = time.perf_counter()
    if starts >= chunk:
        learn(starts // chunk * chunk)
    filled = time.perf_counter()
    learn(chunk)
    first = time.perf_counter()
    learn(chunk)
    second = time.perf_counter()
    return {"construct_s": built - started, "fill_s": filled - built, "first_learn_s": first - filled,
            "second_learn_s": second - first, "chunk": chunk, **pinned}  # fmt: skip


def throughput(side: str, steps: int, warmup: int, seed: int, threads: int) -> dict[str, Any]:
    """Training env steps per second at 8 envs, n_steps 5, after a warm-up (tracing, first updates)."""
    if side == "sb3":
        pinned = common.pin_threads("torch", threads)
        import zoo

        model, _ = zoo.sb3_model("a2c", ENV, seed)  # rl-zoo3's: 8 envs, SB3's n_steps 5
        model.learn(warmup)
        start_steps, started = model.num_timesteps, time.perf_counter()
        model.learn(steps, reset_num_timesteps=False)
        rate = (model.num_timesteps - start_steps) / (time.perf_counter() - started)
        return {"steps_per_s": rate, "n_envs": model.n_envs, "n_steps": model.n_steps, **pinned}
    pinned = common.pin_threads("tf", threads)
    import gymnasium as gym

    import agents
    from agents import make_agent

    model = make_agent("actor-critic", ENV, seed=seed, n_envs=8, n_steps=5)
    model.learn(warmup)
    start_steps, started = model.num_timesteps, time.perf_counter()
    model.learn(steps)
    rate = (model.num_timesteps - start_steps) / (time.perf_counter() - started)
    vec = sorted(type(v).__name__ for v in _attributes(model, 2) if isinstance(v, gym.vector.VectorEnv))
    return {"steps_per_s": rate, "vector_env": vec, "hyperparameters": model.hyperparameters,
            "agents_file": agents.__file__, **pinned}  # fmt: skip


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


TASKS = {"startup": startup, "throughput": throughput, "raw": raw_stepping}


# ---- the parent: what runs in which order ------------------------------------------------------------


def solve_jobs(section: str, seeds: list[int], every: int, episodes: int, cap: int) -> list[dict[str, Any]]:
    ours, theirs, _ = COMPARISONS[section]
    jobs = []
    for seed in seeds:
        for side in ("ours", "sb3"):
            who = (
                {"task": "train_ours", "agent": ours}
                if side == "ours"
                else {"task": "train_sb3", "algo": theirs}
            )
            task = dict(side=side, seed=seed, env=ENV, budget=cap, episodes=episodes, eval_seed=EVAL_SEED,
                        every=every, threshold=SOLVED, threads=1, **who)  # fmt: skip
            jobs.append(dict(script=WORKER, task=task, timeout=3600, label=f"{section} {side} seed {seed}",
                             group=side, size=1))  # fmt: skip
    return jobs


def run(args: argparse.Namespace) -> dict[str, Any]:
    q = args.quick
    episodes = 3 if q else 20
    results: dict[str, Any] = {
        "machine": common.machine(),
        "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        "command": " ".join(["python bench/vs_sb3.py", *sys.argv[1:]]),
        "every": args.every,
        "episodes": episodes,
        "seeds": args.seeds,
        "parallel": args.parallel,
    }
    out = common.OUT / f"results{_suffix(args.tag)}.json"
    only = set(args.only.split(","))

    def keep(section: str) -> Any:
        def on_result(job: dict[str, Any], res: dict[str, Any]) -> str:
            results.setdefault(section, []).append(res)
            common.save_json(out, results)
            if "error" in res or "skipped" in res:
                return f"FAILED: {res.get('error') or res['skipped']}"
            done = f"solved at {res['solve_steps']:,} steps" if res.get("solved") else "not solved"
            return f"{done}, {res.get('solve_seconds') or res['train_seconds']:.1f} s"

        return on_result

    def go(section: str, task: dict[str, Any], pythonpath: str | None = None) -> None:
        res = common.run_worker(SCRIPT, task, 3600, pythonpath)
        results.setdefault(section, []).append(res)
        common.save_json(out, results)
        shown = {k: v for k, v in res.items() if k not in ("hyperparameters", "task")}
        common.log(f"{section}: {shown}")

    for section in ("ac", "dqn"):
        if section in only:
            cap = 10_000 if q else COMPARISONS[section][2]
            common.run_many(
                solve_jobs(section, args.seeds, args.every, episodes, cap), args.parallel, keep(section)
            )
    repeats = 1 if q else 3
    if "startup" in only:
        base = [str(args.baseline)] if args.baseline else []
        order = [("ours", "actor-critic", None), *(("baseline", "actor-critic", p) for p in base),
                 ("sb3", "a2c", None), ("ours", "dqn", None), *(("baseline", "dqn", p) for p in base),
                 ("sb3", "dqn", None)]  # fmt: skip
        for r in range(repeats):
            for side, agent, path in order:
                task = dict(task="startup", side=side, agent=agent, seed=args.seeds[0] + r, threads=1)
                go("startup", task, path)
    steps, warmup = (5000, 1000) if q else (50_000, 5000)
    if "throughput" in only:
        sides = [
            ("ours", None),
            *([("baseline", str(args.baseline))] if args.baseline else []),
            ("sb3", None),
        ]
        for r in range(repeats):
            for side, pythonpath in sides:
                task = dict(task="throughput", side=side, steps=steps, warmup=warmup, seed=r, threads=1)
                go("throughput", task, pythonpath)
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
    parser.add_argument("--seeds", default="1000-1019", help="report seeds (>= 1000), default 1000-1019")
    parser.add_argument(
        "--only", default="ac,dqn,startup,throughput,tabular,threads", help="comma-separated sections"
    )
    parser.add_argument("--every", type=int, default=2500, help="env steps between evaluations (both sides)")
    parser.add_argument(
        "--baseline", type=Path, help="a checkout whose agents/ also runs the start-up and throughput workers"
    )
    parser.add_argument("--parallel", type=int, default=1, choices=(1, 2), help="solve runs at once")
    parser.add_argument("--quick", action="store_true", help="tiny caps, 1 seed: a smoke test of the harness")
    parser.add_argument("--report", type=Path, help="only rewrite results.md and the figure from this JSON")
    parser.add_argument(
        "--tag", default="", help="write bench/out/results_TAG.* (a side run), not bench/results.*"
    )
    parser.add_argument("--notes", type=Path, help="a markdown file appended to results.md as its Notes")
    args = parser.parse_args()
    common.stop_children_with_me()
    args.seeds = common.require_seeds(common.parse_seeds(args.seeds), "report")
    common.require_positive(args, "every")  # 0 evaluated only at the cap; below 0 SB3's callback hung
    if args.baseline and not (args.baseline / "agents" / "__init__.py").is_file():
        common.fail(
            f"--baseline {args.baseline}: no agents/__init__.py there (make one with git worktree add)"
        )
    if args.quick:
        args.seeds, args.every, args.tag = args.seeds[:1], 1000, args.tag or "quick"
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

"""The two measurements the suite, the CartPole comparison and the tuner take: train one agent, ours or SB3's.

Each runs in its own process (`python bench/workers.py --worker '<json task>'`, see common.run_worker), with
its framework pinned to `threads` threads before anything else, and prints one JSON object.

Both sides are measured alike:
- Imports (TensorFlow and our agent's module, or torch and SB3) happen before the clock starts.
- Training seconds run from just before the agent (or SB3's model with its vector env) is built, so
  construction, env creation and graph tracing count; every evaluation is paused out.
- Evaluation is `agents.evaluate` on a fresh `gym.make(env)`, `episodes` greedy episodes reset with seeds
  eval_seed, eval_seed + 1, ...: the same episodes for both sides. SB3's model is wrapped by zoo.Greedy
  (observations normalised with the frozen training statistics where rl-zoo3 uses VecNormalize).
- `every` = 0: train the whole budget (ours: one learn(budget); SB3: one learn(budget)), then evaluate.
  `every` > 0: evaluate whenever `every` more steps are done (ours: learn(every) in a loop; SB3: one
  learn(budget) with a callback that evaluates at the first rollout start at or past each multiple, i.e.
  after the update of every step so far), and stop at the first mean >= `threshold` if one is given.
"""

from __future__ import annotations

import statistics
import sys
import time
from typing import Any

import common

CLASSES = {"actor-critic": "ActorCritic", "dqn": "DQN", "ddpg": "DDPG", "td3": "TD3"}
"""The public class behind each deep agent name (CONTRACT.md): imported before the clock starts."""


class Evaluations:
    """The greedy evaluations of one run, the clock paused around each."""

    def __init__(self, clock: common.Stopwatch, env: str, episodes: int, eval_seed: int) -> None:
        import gymnasium as gym

        import envs  # noqa: F401  (registers RobotMaze-v0, which the presets can be tuned on)
        from agents import evaluate  # imported here, before the clock starts, for both sides

        self.evaluate = evaluate
        self.clock, self.env, self.episodes, self.eval_seed = clock, gym.make(env), episodes, eval_seed
        self.curve: list[tuple[float, int, float]] = []  # (training seconds, env steps, mean return)
        self.returns: list[float] = []
        self.seconds = 0.0

    def __call__(self, policy: Any, steps: int) -> float:
        running = self.clock.running
        self.clock.stop()
        started = time.perf_counter()
        self.returns = [float(r) for r in self.evaluate(policy, self.env, self.episodes, seed=self.eval_seed)]
        self.seconds += time.perf_counter() - started
        mean = statistics.fmean(self.returns)
        self.curve.append((self.clock.total, int(steps), mean))
        if running:
            self.clock.start()
        return mean

    def result(self, steps: int, budget: int, threshold: float | None, **extra: Any) -> dict[str, Any]:
        hit = next((p for p in self.curve if threshold is not None and p[2] >= threshold), None)
        return {
            "num_timesteps": int(steps),
            "budget": budget,
            "train_seconds": self.clock.total,
            "steps_per_s": steps / self.clock.total if self.clock.total else None,
            "final_mean": self.curve[-1][2],
            "final_returns": self.returns,
            "solved": hit is not None,
            "solve_seconds": hit[0] if hit else None,
            "solve_steps": hit[1] if hit else None,
            "curve": self.curve,
            "eval_seconds": self.seconds,
            **extra,
        }


def train_ours(
    agent: str,
    env: str,
    seed: int,
    budget: int,
    episodes: int,
    eval_seed: int,
    threads: int = 1,
    every: int = 0,
    threshold: float | None = None,
    overrides: dict[str, Any] | None = None,
    defaults: bool = False,
) -> dict[str, Any]:
    """`make_agent(agent, env, seed=seed, **overrides)` (its preset; with `defaults`, the class's own defaults
    and no preset), trained for `budget` steps."""
    pinned = common.pin_threads("tf", threads)
    import agents
    from agents import make_agent

    if agent in CLASSES:
        try:
            getattr(agents, CLASSES[agent])  # imports its module (and Keras) before the clock starts
        except AttributeError:
            return {"skipped": f"agent {agent!r} does not exist in this tree (no agents.{CLASSES[agent]})"}
    clock = common.Stopwatch()
    evaluations = Evaluations(clock, env, episodes, eval_seed)
    clock.start()
    if defaults:
        model = agents.agent_class(agent)(env, seed=seed, **(overrides or {}))
    else:
        model = make_agent(agent, env, seed=seed, **(overrides or {}))
    setup = clock.stop()
    clock.start()
    chunk, before = every or budget, -1
    while before < model.num_timesteps < budget:  # (a learn that took no step ends it, never loops)
        before = model.num_timesteps
        model.learn(min(chunk, budget - model.num_timesteps))
        if every and evaluations(model, model.num_timesteps) >= _bar(threshold):
            break
    clock.stop()
    if not evaluations.curve or evaluations.curve[-1][1] != model.num_timesteps:
        evaluations(model, model.num_timesteps)
    return evaluations.result(
        model.num_timesteps, budget, threshold, setup_seconds=setup, hyperparameters=model.hyperparameters,
        agents_file=agents.__file__, **pinned,
    )  # fmt: skip


def train_sb3(
    algo: str,
    env: str,
    seed: int,
    budget: int,
    episodes: int,
    eval_seed: int,
    threads: int = 1,
    every: int = 0,
    threshold: float | None = None,
    defaults: bool = False,
) -> dict[str, Any]:
    """SB3's `algo` with rl-zoo3's hyperparameters (zoo.py; with `defaults`, SB3's own defaults and one env),
    one learn(budget) call."""
    pinned = common.pin_threads("torch", threads)
    import zoo
    from stable_baselines3.common.callbacks import BaseCallback

    sb3_version = zoo.import_sb3()  # every import before the clock
    clock = common.Stopwatch()
    evaluations = Evaluations(clock, env, episodes, eval_seed)
    clock.start()
    model, norm = zoo.sb3_defaults(algo, env, seed) if defaults else zoo.sb3_model(algo, env, seed, budget)
    setup = clock.stop()

    def evaluate() -> float:
        with zoo.Greedy(model, norm) as greedy:
            return evaluations(greedy, model.num_timesteps)

    class PauseToEvaluate(BaseCallback):
        """Evaluates between rollouts (after the update of every step taken so far), clock paused."""

        def __init__(self) -> None:
            super().__init__()
            self.next_eval, self.solved = every, False

        def _on_rollout_start(self) -> None:
            if model.num_timesteps >= self.next_eval:
                self.solved = evaluate() >= _bar(threshold)
                while self.next_eval <= model.num_timesteps:
                    self.next_eval += every

        def _on_step(self) -> bool:
            return not self.solved

    callback = PauseToEvaluate()
    clock.start()
    model.learn(budget, callback=callback if every else None)
    clock.stop()
    if not callback.solved and (not evaluations.curve or evaluations.curve[-1][1] != model.num_timesteps):
        evaluate()  # the budget reached between two evaluations: judge the final policy too
    zoo_hp = "SB3 defaults" if defaults else {**zoo.hyperparameters(algo, env), "zoo_commit": zoo.ZOO_COMMIT}
    return evaluations.result(
        model.num_timesteps, budget, threshold, setup_seconds=setup, hyperparameters=zoo_hp,
        stable_baselines3=sb3_version, vec_normalize=norm is not None, **pinned,
    )  # fmt: skip


def _bar(threshold: float | None) -> float:
    """The mean return that stops training early: none without a threshold."""
    return float("inf") if threshold is None else threshold


TASKS = {"train_ours": train_ours, "train_sb3": train_sb3}

if __name__ == "__main__":
    if "--worker" not in sys.argv:
        raise SystemExit("a worker: run by bench/suite.py, bench/vs_sb3.py and bench/tune.py")
    common.worker_main(TASKS)

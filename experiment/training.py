"""A training session: `agent.learn` in chunks between evaluations and checkpoints, watched by its logs.

    with Session(folder, agent, total_timesteps=50_000, progress=True) as session:
        solved = learn_with_checks(agent, 50_000, session, Checks(eval_env=env, eval_every=5_000))

Everything lands in the session's folder: metrics.csv, tensorboard/, best/ (the best evaluation's save) and,
with `Checks(checkpoint_every=N)`, checkpoint/ (the latest periodic save).
"""

from __future__ import annotations

import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from agents.evaluation import evaluate
from experiment.exact import greedy_episode_return
from experiment.inputs import warn_if_never_updated
from experiment.logs import MetricsLog, TensorBoardLog
from experiment.progress import ProgressBar

if TYPE_CHECKING:
    import gymnasium as gym

    from agents.base import Agent


class Session:
    """What watches one session of training: metrics.csv, TensorBoard scalars, a progress bar, the clock.

    It is `learn`'s callback (called after each finished episode); it never stops training itself.
    """

    def __init__(
        self,
        folder: Path,
        agent: Agent,
        *,
        total_timesteps: int | None = None,
        tensorboard: bool = True,
        progress: bool = False,
        seconds_offset: float = 0.0,
    ) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.agent = agent
        self.seconds_offset = seconds_offset
        self.metrics = MetricsLog(self.folder, agent, clock=lambda: self.seconds)
        self.tensorboard = TensorBoardLog(self.folder / "tensorboard", agent) if tensorboard else None
        self._started = time.perf_counter()  # after TensorFlow's import, which is not training time
        self.progress = ProgressBar(agent, total_timesteps) if progress else None
        self.episodes_logged = len(agent.episode_returns)

    @property
    def seconds(self) -> float:
        """Training time of the whole run so far (evaluations and checkpoints included)."""
        return self.seconds_offset + time.perf_counter() - self._started

    def __call__(self, agent: Agent) -> None:
        self.metrics(agent)
        if self.tensorboard is not None:
            self.tensorboard(agent)
        self.episodes_logged = len(agent.episode_returns)
        self.refresh(agent)

    def log_eval(self, agent: Agent, returns: list[float]) -> tuple[float, float]:
        """Record an evaluation at the agent's current step; returns (mean, std)."""
        mean, std = float(np.mean(returns)), float(np.std(returns))
        self.metrics.log_eval(agent, mean, std)
        if self.tensorboard is not None:
            self.tensorboard.log_eval(agent, mean, std)
        return mean, std

    def refresh(self, agent: Agent) -> None:
        """Flush the rows and move the progress bar to the agent's step counter."""
        self.metrics.flush()
        if self.progress is not None:
            self.progress.update(agent, self.metrics.running_mean)

    def close(self) -> None:
        if self.progress is not None:
            self.progress.close(self.agent, self.metrics.running_mean)
            self.progress = None
        if self.tensorboard is not None:
            self.tensorboard.close()
            self.tensorboard = None
        self.metrics.close()

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class Checks:
    """What `learn_with_checks` does between chunks of learning, and the best evaluation so far."""

    eval_env: gym.Env | None = None
    """Env of the periodic greedy evaluations (a separate one, so training's episode is not disturbed)."""
    eval_every: int = 0
    """Evaluate at every multiple of this many env steps; 0 never."""
    eval_episodes: int = 10
    """Episodes of each evaluation."""
    eval_seed: int | None = None
    """Episode i of every evaluation resets with eval_seed + i, so evaluations compare like with like."""
    checkpoint_every: int = 0
    """Save to checkpoint/ at every multiple of this many env steps; 0 never."""
    stop_at: float | None = None
    """Stop at the first evaluation whose mean return reaches this (an env's reward_threshold)."""
    confirm_episodes: int = 0
    """Before stopping, a run of this many more episodes (seeds confirm_seed + i) must reach stop_at too; on
    an env with a known model and a time limit, the greedy policy's exact expected return must instead."""
    confirm_seed: int | None = None
    best_mean_return: float | None = None
    """The best evaluation so far (kept in best/), carried over when a run resumes."""
    best_step: int | None = None
    stop_value: float | None = None
    """The greedy policy's exact expected return that confirmed the stop, on an env with a model."""


def learn_with_checks(
    agent: Agent,
    timesteps: int,
    session: Session,
    checks: Checks,
    on_save: Callable[[bool], None] | None = None,
) -> bool:
    """`agent.learn` in chunks that end at each evaluation and checkpoint point; True if stopped as solved.

    A new best evaluation saves best/, a checkpoint saves checkpoint/; each then calls `on_save(checkpoint)`,
    so the record of the best (run.json's) never lags behind best/ when a run dies before its next checkpoint
    (`checkpoint` False after a best alone: the rest of the record stays the checkpoint's, a resume's start).
    Ctrl-C saves a checkpoint before the KeyboardInterrupt goes on.
    """
    end = agent.num_timesteps + timesteps
    warn_if_never_updated(getattr(getattr(agent, "config", None), "learning_starts", None), end)
    folder = session.folder
    try:
        while agent.num_timesteps < end:
            next_eval = _next(agent.num_timesteps, checks.eval_every if checks.eval_env is not None else 0)
            next_checkpoint = _next(agent.num_timesteps, checks.checkpoint_every)
            agent.learn(int(min(end, next_eval, next_checkpoint)) - agent.num_timesteps, callback=session)
            session.refresh(agent)
            best = (checks.best_mean_return, checks.best_step)
            solved = agent.num_timesteps >= next_eval and _evaluate(agent, session, checks)
            checkpoint = agent.num_timesteps >= next_checkpoint or solved
            if checkpoint:
                agent.save(folder / "checkpoint")
            if on_save is not None and (checkpoint or (checks.best_mean_return, checks.best_step) != best):
                on_save(checkpoint)
            if solved:
                return True
    except KeyboardInterrupt:
        session.close()
        # Ctrl-C between an episode's record and its log (in `learn`): the checkpoint keeps what was logged,
        # so a resume's metrics.csv and TensorBoard count the episodes the save counts.
        kept = session.episodes_logged
        del agent.episode_returns[kept:], agent.episode_lengths[kept:]
        agent.save(folder / "checkpoint")
        if on_save is not None:
            on_save(True)
        left = end - agent.num_timesteps  # the rest of this command's steps (none in its last evaluation)
        then = f"go on with: python train.py --resume {shlex.quote(str(folder))} --timesteps {left}"
        print(
            f"\ninterrupted at step {agent.num_timesteps}: saved {folder / 'checkpoint'}; "
            f"{then if left > 0 else 'its budget was done'}",
            file=sys.stderr,
        )
        raise
    return False


def _evaluate(agent: Agent, session: Session, checks: Checks) -> bool:
    """A periodic evaluation (a new best is saved); True when it reached `stop_at` and was confirmed."""
    returns = evaluate(agent, checks.eval_env, checks.eval_episodes, seed=checks.eval_seed)
    mean, _ = session.log_eval(agent, returns)
    if checks.best_mean_return is None or mean > checks.best_mean_return:
        checks.best_mean_return, checks.best_step = mean, agent.num_timesteps
        agent.save(session.folder / "best")
    if checks.stop_at is None or mean < checks.stop_at:
        return False
    exact = greedy_episode_return(agent, checks.eval_env)
    if exact is not None:  # a known model (FrozenLake, the maze): the policy's true mean, not a sample
        checks.stop_value = exact
        return exact >= checks.stop_at
    if checks.confirm_episodes:  # ten lucky episodes are not yet a solved task
        more = evaluate(agent, checks.eval_env, checks.confirm_episodes, seed=checks.confirm_seed)
        return float(np.mean(more)) >= checks.stop_at
    return True


def _next(step: int, every: int) -> float:
    """The next multiple of `every` after `step`; never, when `every` is 0."""
    return (step // every + 1) * every if every else float("inf")

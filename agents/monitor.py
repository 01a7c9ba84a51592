"""Watching training: a callback logging each finished episode to metrics.csv, TensorBoard, a progress bar.

    with Monitor("runs/maze", agent, total_timesteps=50_000, progress=True) as monitor:
        agent.learn(50_000, callback=monitor)
        monitor.log_eval(agent, evaluate(agent, "RobotMaze-v0"))

metrics.csv gets one row per finished training episode (kind "train") and one per evaluation (kind "eval").
A second Monitor on the same folder appends, first dropping rows past the agent's step counter, so a run
resumed from an older checkpoint does not count the lost episodes twice. TensorBoard needs TensorFlow, which
is imported (quietly) only when the first Monitor with `tensorboard=True` opens.
"""

from __future__ import annotations

import csv
import os
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from agents.evaluation import evaluate

if TYPE_CHECKING:
    import gymnasium as gym

    from agents.base import Agent

COLUMNS = ("kind", "step", "episode", "return", "length", "running_mean", "eval_mean", "eval_std", "seconds")
"""metrics.csv's header. `running_mean` is the mean return of the last `window` training episodes;
`seconds` is training wall-clock time since the run began (carried over by `seconds_offset` on resume)."""


def quiet_tensorflow() -> Any:
    """Import TensorFlow with its start-up chatter (oneDNN and absl notices on fd 2) swallowed.

    TF_CPP_MIN_LOG_LEVEL does not reach the notices printed before absl's logging starts, so fd 2 itself
    is pointed at a temporary file during the import; if the import fails, what it printed is replayed.
    """
    if "tensorflow" in sys.modules:
        return sys.modules["tensorflow"]
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no fd 2 to borrow: nothing to keep quiet either
        import tensorflow as tf

        return tf
    with tempfile.TemporaryFile() as captured:
        os.dup2(captured.fileno(), 2)
        try:
            import tensorflow as tf
        except BaseException:
            os.dup2(saved, 2)
            captured.seek(0)
            sys.stderr.write(captured.read().decode(errors="replace"))
            raise
        finally:
            os.dup2(saved, 2)
            os.close(saved)
    try:
        from absl import logging as absl_logging

        absl_logging.set_verbosity(absl_logging.ERROR)
    except ImportError:  # pragma: no cover - absl ships with TensorFlow
        pass
    tf.get_logger().setLevel("ERROR")
    return tf


class TensorBoardWriter:
    """Scalars into TensorBoard event files through `tf.summary`, with no need for the tensorboard package.

    `tf.summary.scalar` lives in tensorboard; the core `tf.summary.write` op with the "scalars" plugin
    metadata writes exactly the same records, which TensorBoard shows as scalar charts.
    """

    def __init__(self, logdir: str | os.PathLike) -> None:
        tf = quiet_tensorflow()
        from tensorflow.core.framework import summary_pb2

        self._tf = tf
        self._metadata = summary_pb2.SummaryMetadata(
            plugin_data=summary_pb2.SummaryMetadata.PluginData(plugin_name="scalars")
        )
        self._writer = tf.summary.create_file_writer(str(logdir))

    def scalars(self, step: int, values: dict[str, float]) -> None:
        tf = self._tf
        with self._writer.as_default():
            for tag, value in values.items():
                tf.summary.write(
                    tag, tf.constant(float(value), tf.float32), step=int(step), metadata=self._metadata
                )

    def close(self) -> None:
        self._writer.flush()
        self._writer.close()


def agent_metrics(agent: Agent) -> dict[str, float]:
    """The agent's own training signals: `train_metrics()` (losses, entropy) if it has one, and `epsilon`."""
    out: dict[str, float] = {}
    train_metrics = getattr(agent, "train_metrics", None)
    if callable(train_metrics):  # NaN (no update yet) is left out rather than plotted
        out.update({k: float(v) for k, v in train_metrics().items() if np.isfinite(v)})
    epsilon = getattr(agent, "epsilon", None)
    if isinstance(epsilon, (int, float)) and "epsilon" not in out:
        out["epsilon"] = float(epsilon)
    return out


class Monitor:
    """A `learn` callback: after each finished episode, a CSV row, TensorBoard scalars and a progress tick.

    `folder` receives metrics.csv and `tensorboard/`. `total_timesteps` sizes the progress bar (steps of this
    session, counted from the agent's step counter when the Monitor opens). The callback never stops
    training; wrap it if you want that.
    """

    def __init__(
        self,
        folder: str | os.PathLike,
        agent: Agent,
        *,
        total_timesteps: int | None = None,
        tensorboard: bool = True,
        progress: bool = False,
        window: int = 100,
        seconds_offset: float = 0.0,
    ) -> None:
        self.folder = Path(folder)
        self.agent = agent
        self.folder.mkdir(parents=True, exist_ok=True)
        self.csv_path = self.folder / "metrics.csv"
        self.start_step = agent.num_timesteps
        self.total_timesteps = total_timesteps
        self.seconds_offset = seconds_offset
        self._recent: deque[float] = deque(agent.episode_returns[-window:], maxlen=window)
        self._file, self._csv = self._open_csv(agent.num_timesteps)
        self._tb = TensorBoardWriter(self.folder / "tensorboard") if tensorboard else None
        self._started = time.perf_counter()  # after TensorFlow's import, which is not training time
        self._progress = None
        if progress:
            self._start_progress()

    # ---- metrics.csv ------------------------------------------------------------------------------
    def _open_csv(self, step: int) -> tuple[Any, csv.DictWriter]:
        """Open for appending, keeping only whole rows up to `step` (the agent's state) from a session before.

        A row past the loaded step (written after the last checkpoint of a killed run) or torn by a crash
        (its last field missing) is dropped; the kept rows are written to a new file that replaces the old
        one in one step, so a kill here loses nothing either.
        """
        kept: list[dict[str, str]] = []
        if self.csv_path.is_file():
            with self.csv_path.open(newline="") as f:
                kept = [row for row in csv.DictReader(f) if _whole(row) and int(row["step"]) <= step]
        tmp = self.csv_path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(kept)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.csv_path)
        f = self.csv_path.open("a", newline="")
        return f, csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")

    @property
    def seconds(self) -> float:
        """Training time of the whole run so far."""
        return self.seconds_offset + time.perf_counter() - self._started

    # ---- the callback -----------------------------------------------------------------------------
    def __call__(self, agent: Agent) -> None:
        episode_return, length = agent.episode_returns[-1], agent.episode_lengths[-1]
        self._recent.append(episode_return)
        running = float(np.mean(self._recent))
        step = agent.num_timesteps
        self._csv.writerow(
            {
                "kind": "train",
                "step": step,
                "episode": len(agent.episode_returns),
                "return": episode_return,
                "length": length,
                "running_mean": f"{running:.6g}",
                "seconds": f"{self.seconds:.3f}",
            }
        )
        if self._tb is not None:
            scalars = {
                "episode/return": episode_return,
                "episode/length": length,
                "episode/running_mean": running,
            }
            scalars.update({f"train/{k}": v for k, v in agent_metrics(agent).items()})
            self._tb.scalars(step, scalars)
        self.refresh(agent)

    def log_eval(self, agent: Agent, returns: list[float]) -> tuple[float, float]:
        """Record an evaluation of the agent at its current step; returns (mean, std)."""
        mean, std = float(np.mean(returns)), float(np.std(returns))
        self._csv.writerow(
            {
                "kind": "eval",
                "step": agent.num_timesteps,
                "episode": len(agent.episode_returns),
                "eval_mean": f"{mean:.6g}",
                "eval_std": f"{std:.6g}",
                "seconds": f"{self.seconds:.3f}",
            }
        )
        self._file.flush()
        if self._tb is not None:
            self._tb.scalars(agent.num_timesteps, {"eval/mean_return": mean, "eval/std_return": std})
        return mean, std

    # ---- the progress bar (rich, on stderr) -------------------------------------------------------
    def _start_progress(self) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self._progress = Progress(
            TextColumn("[bold]training"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[sps]:>6.0f} steps/s"),
            TextColumn("mean return {task.fields[mean]}"),
            TimeElapsedColumn(),
            console=Console(stderr=True),
        )
        self._progress.start()
        self._task = self._progress.add_task("train", total=self.total_timesteps, sps=0.0, mean="-")

    def refresh(self, agent: Agent) -> None:
        """Move the progress bar to the agent's step counter (call it after `learn` returns, too)."""
        self._file.flush()
        if self._progress is None:
            return
        done = agent.num_timesteps - self.start_step
        elapsed = max(time.perf_counter() - self._started, 1e-9)
        mean = f"{np.mean(self._recent):.2f}" if self._recent else "-"
        self._progress.update(self._task, completed=done, sps=done / elapsed, mean=mean)

    def close(self) -> None:
        if self._progress is not None:
            self.refresh(self.agent)  # the steps after the last finished episode count too
            self._progress.stop()
            self._progress = None
        if self._tb is not None:
            self._tb.close()
            self._tb = None
        if not self._file.closed:
            self._file.close()

    def __enter__(self) -> Monitor:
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
    """Before stopping, a run of this many more episodes (seeds confirm_seed + i) must reach stop_at too."""
    confirm_seed: int | None = None
    best_mean_return: float | None = None
    """The best evaluation so far (kept in best/), carried over when a run resumes."""
    best_step: int | None = None


def learn_with_checks(
    agent: Agent,
    timesteps: int,
    monitor: Monitor,
    checks: Checks,
    on_checkpoint: Callable[[], None] | None = None,
) -> bool:
    """`agent.learn` in chunks that end at each evaluation and checkpoint point; True if stopped as solved.

    Everything lands in `monitor.folder`: a new best evaluation saves best/, a checkpoint saves checkpoint/
    and then calls `on_checkpoint`. Ctrl-C saves a checkpoint before the KeyboardInterrupt goes on.
    """
    end = agent.num_timesteps + timesteps
    folder = monitor.folder
    try:
        while agent.num_timesteps < end:
            next_eval = _next(agent.num_timesteps, checks.eval_every if checks.eval_env is not None else 0)
            next_checkpoint = _next(agent.num_timesteps, checks.checkpoint_every)
            agent.learn(int(min(end, next_eval, next_checkpoint)) - agent.num_timesteps, callback=monitor)
            monitor.refresh(agent)
            solved = False
            if agent.num_timesteps >= next_eval:
                returns = evaluate(agent, checks.eval_env, checks.eval_episodes, seed=checks.eval_seed)
                mean, _ = monitor.log_eval(agent, returns)
                if checks.best_mean_return is None or mean > checks.best_mean_return:
                    checks.best_mean_return, checks.best_step = mean, agent.num_timesteps
                    agent.save(folder / "best")
                solved = checks.stop_at is not None and mean >= checks.stop_at
                if solved and checks.confirm_episodes:  # ten lucky episodes are not yet a solved task
                    more = evaluate(agent, checks.eval_env, checks.confirm_episodes, seed=checks.confirm_seed)
                    solved = float(np.mean(more)) >= checks.stop_at
            if agent.num_timesteps >= next_checkpoint or solved:
                agent.save(folder / "checkpoint")
                if on_checkpoint is not None:
                    on_checkpoint()
            if solved:
                return True
    except KeyboardInterrupt:
        monitor.close()
        agent.save(folder / "checkpoint")
        if on_checkpoint is not None:
            on_checkpoint()
        print(f"\ninterrupted at step {agent.num_timesteps}: saved {folder / 'checkpoint'}", file=sys.stderr)
        raise
    return False


def _next(step: int, every: int) -> float:
    """The next multiple of `every` after `step`; never, when `every` is 0."""
    return (step // every + 1) * every if every else float("inf")


def _whole(row: dict[str, str | None]) -> bool:
    """A metrics row that was written completely: its step parses and its last column is there."""
    try:
        int(row.get("step") or "")
    except ValueError:
        return False
    return bool(row.get(COLUMNS[-1]))

"""What a run writes while it trains: metrics.csv rows and TensorBoard scalars, one callback each.

metrics.csv gets a row per finished training episode (kind "train") and one per evaluation (kind "eval").
A log opened again on the same folder appends, first dropping rows past the agent's step counter, so a run
resumed from an older checkpoint does not count the lost episodes twice.
"""

from __future__ import annotations

import csv
import os
from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from experiment.event_files import EventWriter, drop_events_past

if TYPE_CHECKING:
    from agents.base import Agent

COLUMNS = ("kind", "step", "episode", "return", "length", "running_mean", "eval_mean", "eval_std", "seconds")
"""metrics.csv's header. `running_mean` is the mean return of the last `window` training episodes;
`seconds` is training wall-clock time since the run began."""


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


class MetricsLog:
    """metrics.csv of a run folder: a callback writing a row per finished training episode."""

    def __init__(self, folder: Path, agent: Agent, clock: Any, window: int = 100) -> None:
        self.path = folder / "metrics.csv"
        self.clock = clock
        self._recent: deque[float] = deque(agent.episode_returns[-window:], maxlen=window)
        self._file = self._reopen(agent.num_timesteps)
        self._csv = csv.DictWriter(self._file, fieldnames=COLUMNS, extrasaction="ignore")

    def _reopen(self, step: int) -> Any:
        """Keep only whole rows up to `step` (the agent's state) from a session before, then append.

        A row past the loaded step (written after the last checkpoint of a killed run) or torn by a crash
        (its last field missing) is dropped; the kept rows go to a new file that replaces the old one in one
        step, so a kill here loses nothing either.
        """
        kept: list[dict[str, str]] = []
        if self.path.is_file():
            with self.path.open(newline="") as f:
                kept = [row for row in csv.DictReader(f) if _whole(row) and int(row["step"]) <= step]
        tmp = self.path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(kept)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
        return self.path.open("a", newline="")

    @property
    def running_mean(self) -> float:
        return float(np.mean(self._recent)) if self._recent else float("nan")

    def __call__(self, agent: Agent) -> None:
        self._recent.append(agent.episode_returns[-1])
        self._csv.writerow(
            {
                "kind": "train",
                "step": agent.num_timesteps,
                "episode": len(agent.episode_returns),
                "return": agent.episode_returns[-1],
                "length": agent.episode_lengths[-1],
                "running_mean": f"{self.running_mean:.6g}",
                "seconds": f"{self.clock():.3f}",
            }
        )

    def log_eval(self, agent: Agent, mean: float, std: float) -> None:
        self._csv.writerow(
            {
                "kind": "eval",
                "step": agent.num_timesteps,
                "episode": len(agent.episode_returns),
                "eval_mean": f"{mean:.6g}",
                "eval_std": f"{std:.6g}",
                "seconds": f"{self.clock():.3f}",
            }
        )
        self.flush()

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


def _whole(row: dict[str, str | None]) -> bool:
    """A metrics row that was written completely: its step parses and its last column is there."""
    try:
        int(row.get("step") or "")
    except ValueError:
        return False
    return bool(row.get(COLUMNS[-1]))


class TensorBoardLog:
    """Scalars into TensorBoard event files, written in plain Python (experiment/event_files.py).

    A tabular run never imports TensorFlow for them, and a resumed run first drops what a killed one wrote
    past its save. A call's scalars go into one Event.
    """

    def __init__(self, logdir: Path, agent: Agent, window: int = 100) -> None:
        drop_events_past(logdir, agent.num_timesteps)
        self._writer = EventWriter(logdir)
        self._recent: deque[float] = deque(agent.episode_returns[-window:], maxlen=window)

    def scalars(self, step: int, values: dict[str, float]) -> None:
        self._writer.scalars(int(step), {tag: float(v) for tag, v in values.items()})

    def __call__(self, agent: Agent) -> None:
        self._recent.append(agent.episode_returns[-1])
        scalars = {
            "episode/return": agent.episode_returns[-1],
            "episode/length": agent.episode_lengths[-1],
            "episode/running_mean": float(np.mean(self._recent)),
        }
        scalars.update({f"train/{k}": v for k, v in agent_metrics(agent).items()})
        self.scalars(agent.num_timesteps, scalars)

    def log_eval(self, agent: Agent, mean: float, std: float) -> None:
        self.scalars(agent.num_timesteps, {"eval/mean_return": mean, "eval/std_return": std})

    def close(self) -> None:
        self._writer.close()

"""The progress bar of a training session (rich, on stderr): steps, steps per second, recent mean return."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

if TYPE_CHECKING:
    from agents.base import Agent


class ProgressBar:
    """`total` steps of this session, counted from the agent's step counter when the bar opens."""

    def __init__(self, agent: Agent, total: int | None, label: str = "training") -> None:
        self.start_step = agent.num_timesteps
        self._started = time.perf_counter()
        self._bar = Progress(
            TextColumn(f"[bold]{label}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[sps]:>6.0f} steps/s"),
            TextColumn("mean return {task.fields[mean]}"),
            TimeElapsedColumn(),
            console=Console(stderr=True),
        )
        self._bar.start()
        self._task = self._bar.add_task(label, total=total, sps=0.0, mean="-")

    def update(self, agent: Agent, running_mean: float) -> None:
        done = agent.num_timesteps - self.start_step
        elapsed = max(time.perf_counter() - self._started, 1e-9)
        mean = "-" if running_mean != running_mean else f"{running_mean:.2f}"  # NaN before any episode
        self._bar.update(self._task, completed=done, sps=done / elapsed, mean=mean)

    def close(self, agent: Agent, running_mean: float) -> None:
        self.update(agent, running_mean)  # the steps after the last finished episode count too
        self._bar.stop()

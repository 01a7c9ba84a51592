"""The progress bar of a training session (rich, on stderr): steps, steps per second, recent mean return."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Column

if TYPE_CHECKING:
    from agents.base import Agent


class ProgressBar:
    """`total` steps of this session, counted from the agent's step counter when the bar opens."""

    def __init__(self, agent: Agent, total: int | None, label: str = "training") -> None:
        self.start_step = agent.num_timesteps
        self._started = time.perf_counter()
        self.total = total
        # The numbers in one column, the bar (at most rich's default 40 cells) in what is left: on a 60-column
        # terminal rich's own columns kept five cells of bar and cut 20000/20000 to "200…".
        self._bar = Progress(
            TextColumn(f"[bold]{label}"),
            BarColumn(bar_width=None, table_column=Column(ratio=1, max_width=40)),
            TextColumn(
                "{task.fields[steps]} {task.fields[sps]:>6.0f} steps/s mean return {task.fields[mean]}",
                table_column=Column(no_wrap=True),
            ),
            TimeElapsedColumn(),
            console=Console(stderr=True),
        )
        self._bar.start()
        self._task = self._bar.add_task(label, total=total, sps=0.0, mean="-", steps=self._steps(0))

    def _steps(self, done: int) -> str:
        """Steps done of the total, as rich's MofNCompleteColumn writes them: "  2000/20000"."""
        total = "?" if self.total is None else str(self.total)
        return f"{done:>{len(total)}}/{total}"

    def update(self, agent: Agent, running_mean: float) -> None:
        done = agent.num_timesteps - self.start_step
        elapsed = max(time.perf_counter() - self._started, 1e-9)
        mean = "-" if running_mean != running_mean else f"{running_mean:.2f}"  # NaN before any episode
        self._bar.update(self._task, completed=done, sps=done / elapsed, mean=mean, steps=self._steps(done))

    def close(self, agent: Agent, running_mean: float) -> None:
        self.update(agent, running_mean)  # the steps after the last finished episode count too
        self._bar.stop()

"""The suite's rows (bench/suite.py): ours and SB3's algorithm on one env at rl-zoo3's budget, and the target
each row must meet (issues 13, 14 and 15)."""

from __future__ import annotations

import dataclasses

import common
import zoo

NAN = float("nan")


@dataclasses.dataclass(frozen=True)
class Row:
    id: str
    agent: str  # ours, a make_agent name
    algo: str  # SB3's, a zoo.HYPERPARAMS key
    env: str
    budget: int
    target: float  # our mean return must reach it
    seconds_share: float = 1.0  # our median seconds <= this x SB3's
    issue: int = 15
    default: bool = True
    defaults: bool = False
    """Both sides with their library's defaults (ours: no preset; SB3: its defaults, one env): the target is
    then SB3's own mean, the issue-13 check that our defaults are no worse than SB3's."""

    @property
    def score(self) -> float:
        return zoo.SCORES[(self.algo, self.env)]


ROWS = [
    Row("ac-acrobot", "actor-critic", "a2c", "Acrobot-v1", 500_000, -83.4),
    Row("ac-lunar", "actor-critic", "a2c", "LunarLander-v3", 200_000, 155.8),
    Row("ac-mountaincar", "actor-critic", "a2c", "MountainCar-v0", 1_000_000, -111.3),
    Row("ac-pendulum", "actor-critic", "a2c", "Pendulum-v1", 1_000_000, -163.0),
    Row("ac-mcc", "actor-critic", "a2c", "MountainCarContinuous-v0", 100_000, 91.2),
    Row("dqn-acrobot", "dqn", "dqn", "Acrobot-v1", 100_000, -76.6),
    Row("dqn-lunar", "dqn", "dqn", "LunarLander-v3", 100_000, 154.4),
    Row("dqn-mountaincar", "dqn", "dqn", "MountainCar-v0", 120_000, -100.8),
    Row("td3-pendulum", "td3", "td3", "Pendulum-v1", 20_000, -152.0, 0.5, 14),
    Row("ddpg-pendulum", "ddpg", "ddpg", "Pendulum-v1", 20_000, -152.0, 0.5, 14),
    Row("td3-lunarcont", "td3", "td3", "LunarLanderContinuous-v3", 300_000, 207.0, 0.5, 14),
    Row("td3-mcc", "td3", "td3", "MountainCarContinuous-v0", 300_000, 93.5, 0.5, 14),
    # not asked for by an issue; run them with --rows
    Row("ddpg-lunarcont", "ddpg", "ddpg", "LunarLanderContinuous-v3", 300_000, 230.2, 0.5, 14, False),
    Row("ddpg-mcc", "ddpg", "ddpg", "MountainCarContinuous-v0", 300_000, 93.5, 0.5, 14, False),
    # issue 13: the defaults (no preset) no worse than SB3's defaults on Acrobot (rl-zoo3's budgets)
    Row("ac-acrobot-defaults", "actor-critic", "a2c", "Acrobot-v1", 500_000, NAN, 1.0, 13, defaults=True),
    Row("dqn-acrobot-defaults", "dqn", "dqn", "Acrobot-v1", 100_000, NAN, 1.0, 13, defaults=True),
]
BY_ID = {row.id: row for row in ROWS}


def pick_rows(text: str) -> list[Row]:
    if text in ("default", "all"):
        return [row for row in ROWS if row.default or text == "all"]
    unknown = [r for r in text.split(",") if r not in BY_ID]
    if unknown:
        common.fail(f"unknown row(s) {', '.join(unknown)}; choose from {', '.join(BY_ID)} (or all, default)")
    return [BY_ID[r] for r in text.split(",")]

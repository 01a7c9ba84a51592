"""What the tabular agents share: Discrete spaces only, and their numpy tables saved in tables.npz.

A mixin beside `Agent` rather than a layer under it, so TDControl's three targets sit two levels below the
base and TabularActorCritic one: `class TDControl(Tables, Agent)`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from agents import saving


class Tables:
    """Discrete observation and action spaces, and the arrays named in `tables`, saved and restored."""

    tables: ClassVar[tuple[str, ...]] = ()
    """Attribute names of the arrays saved in tables.npz."""
    observation_space: gym.spaces.Discrete
    action_space: gym.spaces.Discrete

    @classmethod
    def check_spaces(cls, observation_space: gym.Space, action_space: gym.Space) -> None:
        for what, space in (("observation", observation_space), ("action", action_space)):
            if not isinstance(space, gym.spaces.Discrete):
                raise ValueError(f"{cls.__name__} needs a Discrete {what} space, got {space}")

    @property
    def n_states(self) -> int:
        return int(self.observation_space.n)

    @property
    def n_actions(self) -> int:
        return int(self.action_space.n)

    def _save(self, folder: Path) -> None:
        np.savez(folder / "tables.npz", **{name: getattr(self, name) for name in self.tables})

    @classmethod
    def _read_state(cls, folder: Path) -> dict[str, Any]:
        return saving.load_npz(folder / "tables.npz", cls.tables)

    def _set_state(self, state: dict[str, Any]) -> None:
        """Install saved tables, refusing any whose shape does not fit this env's spaces."""
        for name in self.tables:
            current = getattr(self, name)
            if state[name].shape != current.shape:
                raise ValueError(
                    f"tables.npz: {name} has shape {state[name].shape}, expected {current.shape}"
                )
        for name in self.tables:
            setattr(self, name, state[name].astype(getattr(self, name).dtype))

"""What the tabular agents share: Discrete spaces, one env, the episode loop's bookkeeping, tables.npz."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents import saving
from agents.base import Agent


class TabularAgent(Agent):
    """An agent whose state is a few numpy tables indexed by the Discrete observation."""

    tables: tuple[str, ...] = ()
    """Attribute names of the arrays saved in tables.npz."""
    _env_seeded = False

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

    def _start_episode(self) -> int:
        """Reset the env, seeding it from the agent's stream the first time (and after a load)."""
        self._begin_episode()
        seed = None if self._env_seeded else self._reset_seed()
        self._env_seeded = True
        obs, _ = self.env.reset(seed=seed)
        return int(obs) - self.observation_space.start

    def _env_step(self, a: int) -> tuple[int, float, bool, bool]:
        """Step the env with action index `a`; a non-finite reward is refused before it reaches a table."""
        obs, reward, terminated, truncated, _ = self.env.step(a + self.action_space.start)
        reward = float(reward)
        if not math.isfinite(reward):
            raise FloatingPointError(
                f"the env returned a non-finite reward {reward} at step {self.num_timesteps}"
            )
        return int(obs) - self.observation_space.start, reward, bool(terminated), bool(truncated)

    def _save(self, folder: Path) -> None:
        np.savez(folder / "tables.npz", **{name: getattr(self, name) for name in self.tables})

    @classmethod
    def _read_state(cls, folder: Path) -> dict[str, Any]:
        return saving.load_npz(folder / "tables.npz", cls.tables)

    def _set_state(self, state: dict[str, Any]) -> None:
        for name in self.tables:
            current = getattr(self, name)
            if state[name].shape != current.shape:
                raise ValueError(
                    f"tables.npz: {name} has shape {state[name].shape}, expected {current.shape}"
                )
            setattr(self, name, state[name].astype(current.dtype))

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
from agents.env_checks import check_space


class Tables:
    """Discrete observation and action spaces, and the arrays named in `tables`, saved and restored."""

    tables: ClassVar[tuple[str, ...]] = ()
    """Attribute names of the arrays saved in tables.npz."""
    optional_tables: ClassVar[tuple[str, ...]] = ()
    """Those of `tables` a save of an older version may lack; `_setup`'s arrays stand in for them."""
    observation_space: gym.spaces.Discrete
    action_space: gym.spaces.Discrete

    @classmethod
    def check_spaces(cls, observation_space: gym.Space, action_space: gym.Space) -> None:
        for what, space in (("observation", observation_space), ("action", action_space)):
            check_space(cls.__name__, what, space, gym.spaces.Discrete)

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
        required = tuple(name for name in cls.tables if name not in cls.optional_tables)
        return saving.load_npz(folder / "tables.npz", required)

    def _set_state(self, state: dict[str, Any]) -> None:
        """Install saved tables, refusing any whose shape does not fit this env's spaces, or that holds
        anything but finite numbers (a NaN would load silently, then fail in numpy's words in learn())."""
        present = [name for name in self.tables if name in state]
        for name in present:
            current, saved = getattr(self, name), state[name]
            if saved.shape != current.shape:
                raise ValueError(f"tables.npz: {name} has shape {saved.shape}, expected {current.shape}")
            if saved.dtype.kind not in "biuf":
                raise ValueError(f"tables.npz: {name} is not numbers ({saved.dtype})")
            if saved.dtype.kind == "f" and not np.isfinite(saved).all():
                raise ValueError(f"tables.npz: {name} holds NaN or infinite values")
        for name in present:
            setattr(self, name, state[name].astype(getattr(self, name).dtype))


def visit_step_size(base: float, visits: float, decay: float, start: int = 0) -> float:
    """An entry's `visits`-th step size (visits >= 1): `base`, then `base * (start / visits)**decay`.

    decay 0 is the constant step size; decay in (0.5, 1] meets Robbins-Monro (sum alpha = inf, sum
    alpha^2 < inf) per entry, so stochastic targets (slip) are averaged to their mean instead of chased
    forever. The first `start` updates keep the full `base`: at gamma 0.99 an early bootstrapped error
    (the optimistic initial value) only shrinks like exp(-(1 - gamma) * sum alpha), so decaying from the
    first visit on would leave it in the table for the whole budget.
    """
    if decay == 0.0 or visits <= start:
        return base
    return base * (max(start, 1) / visits) ** decay

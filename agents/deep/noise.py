"""Exploration noise for deterministic policies (DDPG, TD3), as Stable-Baselines3's action noise.

Noise lives in the normalised action space [-1, 1] (SB3's scaled actions): a sigma of 0.1 is a tenth of half
the action range in every dimension, whatever the bounds. Every draw takes the agent's generator, so a
saved and reloaded agent explores exactly as the one that kept running.
"""

from __future__ import annotations

import numpy as np


class NormalNoise:
    """Independent Gaussian noise N(0, sigma^2) at every step."""

    def __init__(self, sigma: np.ndarray) -> None:
        self.sigma = np.asarray(sigma, np.float64)

    def __call__(self, rng: np.random.Generator) -> np.ndarray:
        return self.sigma * rng.standard_normal(self.sigma.shape)

    def reset(self) -> None:
        """Nothing to forget between episodes."""

    def state(self) -> dict[str, np.ndarray]:
        return {}

    def set_state(self, arrays: dict[str, np.ndarray]) -> None:
        """Stateless."""


class OrnsteinUhlenbeckNoise:
    """Temporally correlated noise: x += theta (mu - x) dt + sigma sqrt(dt) N(0, 1), from x = 0.

    SB3's defaults (theta 0.15, dt 0.01, mu 0): the process drifts slowly, so consecutive actions push the
    same way, which is what gets a car up MountainCar's hill. It restarts from 0 with every episode.
    """

    def __init__(self, sigma: np.ndarray, theta: float = 0.15, dt: float = 1e-2) -> None:
        self.sigma = np.asarray(sigma, np.float64)
        self.theta, self.dt = theta, dt
        self.x = np.zeros_like(self.sigma)

    def __call__(self, rng: np.random.Generator) -> np.ndarray:
        drift = self.theta * (0.0 - self.x) * self.dt
        self.x = self.x + drift + self.sigma * np.sqrt(self.dt) * rng.standard_normal(self.sigma.shape)
        return self.x

    def reset(self) -> None:
        self.x = np.zeros_like(self.sigma)

    def state(self) -> dict[str, np.ndarray]:
        return {"noise_x": self.x.copy()}

    def set_state(self, arrays: dict[str, np.ndarray]) -> None:
        x = arrays.get("noise_x")
        if x is None or x.shape != self.x.shape:
            raise ValueError(f"state.npz lacks the Ornstein-Uhlenbeck noise state of shape {self.x.shape}")
        self.x = np.asarray(x, np.float64).copy()


NOISES = {"normal": NormalNoise, "ornstein-uhlenbeck": OrnsteinUhlenbeckNoise}


def make_noise(kind: str, std: float, n: int) -> NormalNoise | OrnsteinUhlenbeckNoise:
    """`kind`'s noise with sigma = std in each of `n` action dimensions (rl-zoo3's noise_type / noise_std)."""
    return NOISES[kind](np.full(n, std))

"""Evaluation: play whole episodes with an agent's policy, as Stable-Baselines3's evaluate_policy does."""

from __future__ import annotations

from typing import TYPE_CHECKING

import gymnasium as gym

from agents import saving
from agents.base import check_count, make_env

if TYPE_CHECKING:
    from agents.base import Agent


def evaluate(
    agent: Agent,
    env: gym.Env | str,
    n_episodes: int = 10,
    deterministic: bool = True,
    seed: int | None = None,
) -> list[float]:
    """The undiscounted returns of `n_episodes` episodes; with `seed`, episode i resets with seed + i."""
    env = make_env(env)
    n_episodes = check_count("n_episodes", n_episodes)
    for what in ("observation", "action"):  # other spaces: nonsense, or a failure mid-episode
        mine = getattr(agent, f"{what}_space", None)  # any object with predict() plays (SB3's duck typing)
        if isinstance(mine, gym.spaces.Discrete | gym.spaces.Box):
            whose = f"{type(agent).__name__}'s"
            saving.check_space_fits(what, saving.space_to_json(mine), getattr(env, f"{what}_space"), whose)
    returns = []
    for i in range(n_episodes):
        obs, _ = env.reset(seed=None if seed is None else seed + i)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(agent.predict(obs, deterministic))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return returns

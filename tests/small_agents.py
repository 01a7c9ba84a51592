"""Small, fast deep agents for tests of saving and loading (not for tests that learn)."""

from __future__ import annotations

import gymnasium as gym

from agents import DQN, ActorCritic

AC = dict(hidden=(16,), n_envs=2, n_steps=5)
FAST_DQN = dict(hidden=(16,), learning_starts=100, train_freq=10, gradient_steps=2, batch_size=16)
FAST_DQN.update(buffer_size=1000, target_update_interval=50, epsilon_decay_steps=200)


def build(name: str, env: gym.Env | str = "CartPole-v1", seed: int = 0, **extra) -> ActorCritic | DQN:
    return (
        ActorCritic(env, seed=seed, **{**AC, **extra})
        if name == "ActorCritic"
        else DQN(env, seed=seed, **{**FAST_DQN, **extra})
    )

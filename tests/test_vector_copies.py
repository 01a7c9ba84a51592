"""ActorCritic steps n_envs copies of the env it was given: each copy must be that env, as the user made it.

Deep copies keep what a remake from the spec loses (an attribute set on the env, a wrapper's running
statistics, a wrapper class gym.make cannot find again); a remake is the fallback, and the one way for an
env that renders to a window.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils import RecordConstructorArgs

from agents import ActorCritic

SMALL = {"n_envs": 2, "n_steps": 2, "hidden": [8]}


def copies(env: gym.Env) -> list[gym.Env]:
    agent = ActorCritic(env, seed=0, **SMALL).learn(4)
    assert agent.num_timesteps == 4
    return list(agent.runner.venv.envs)


def test_an_attribute_and_a_wrappers_statistics_carry_over():
    env = gym.make("CartPole-v1")
    env.unwrapped.theta_threshold_radians = 1.0  # a user's easier CartPole
    assert all(c.unwrapped.theta_threshold_radians == 1.0 for c in copies(env))
    normalized = gym.wrappers.NormalizeObservation(gym.make("CartPole-v1"))
    normalized.reset(seed=0)
    for _ in range(50):
        if any(normalized.step(0)[2:4]):  # an episode ended: start the next
            normalized.reset()
    seen = normalized.get_wrapper_attr("obs_rms").count
    for c in copies(normalized):  # 2 steps of each copy, and its reset, on top of the user's statistics
        assert c.get_wrapper_attr("obs_rms").count == pytest.approx(seen + 3)


def test_a_wrapper_gym_make_cannot_find_again_trains():
    class Scaled(gym.RewardWrapper, RecordConstructorArgs):  # defined in a function: no importable path
        def __init__(self, env: gym.Env, k: float) -> None:
            RecordConstructorArgs.__init__(self, k=k)
            gym.RewardWrapper.__init__(self, env)
            self.k = k

        def reward(self, reward: float) -> float:
            return self.k * reward

    class Halved(gym.wrappers.TransformReward):  # recorded with its parent's arguments, not its own
        def __init__(self, env: gym.Env, k: float) -> None:
            super().__init__(env, lambda r: r * k)

    for env in (Scaled(gym.make("CartPole-v1"), 2.0), Halved(gym.make("CartPole-v1"), 0.5)):
        agent = ActorCritic(env, seed=0, **SMALL).learn(200)
        k = 2.0 if isinstance(env, Scaled) else 0.5
        assert agent.episode_returns == [k * n for n in agent.episode_lengths]  # k a step: the user's env


def test_a_render_mode_is_kept_except_a_window():
    assert [c.render_mode for c in copies(gym.make("CartPole-v1", render_mode="rgb_array"))] == [
        "rgb_array"
    ] * 2
    frame = copies(gym.make("CartPole-v1", render_mode="rgb_array"))[0].render()
    assert isinstance(frame, np.ndarray) and frame.ndim == 3
    # "human" would open a window per copy: remade from the spec without it (the env itself is never reset)
    assert [c.render_mode for c in copies(gym.make("CartPole-v1", render_mode="human"))] == [None, None]

"""An env that returns its own state array, updated in place from step to step (`self.state += 1; return
self.state, ...`, a common way to write one), is learned from as if it returned a new array each time."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from agents import DDPG, DQN, TD3, ActorCritic


class InPlace(gym.Env):
    """obs = [steps so far], one array for the whole life of the env; truncated at step 5."""

    observation_space = gym.spaces.Box(0.0, 100.0, (1,), np.float32)

    def __init__(self, box_actions: bool = False) -> None:
        box = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.action_space = box if box_actions else gym.spaces.Discrete(2)
        self.state = np.zeros(1, np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state[:] = 0.0
        return self.state, {}

    def step(self, action):
        self.state += 1.0
        return self.state, 1.0, False, bool(self.state[0] >= 5), {}


STEPS = np.array([0, 1, 2, 3, 4, 0, 1, 2], np.float32)
"""s of the first eight transitions: two episodes of five steps from a reset at 0."""


@pytest.mark.parametrize("cls", [DQN, DDPG, TD3])
def test_the_replay_holds_each_transitions_own_two_observations(cls: type) -> None:
    # Every stored s was its s' (obs [1 2 3 4 5 1 ...], next_obs the same): the agent kept the env's array
    # as the next step's s, and the env's next step moved it on.
    agent = cls(InPlace(box_actions=cls is not DQN), seed=0, learning_starts=100)
    agent.learn(8)
    buffer = agent.replay_buffer
    np.testing.assert_array_equal(buffer.obs[:8, 0], STEPS)
    np.testing.assert_array_equal(buffer.next_obs[:8, 0], STEPS + 1)  # the truncated step's s' is 5


def test_actor_critic_bootstraps_a_truncation_from_the_final_observation_not_the_next_reset() -> None:
    # The vector env keeps the step's array as the final observation and then resets the env, which set that
    # same array to 0: every truncated episode bootstrapped from V(reset state) instead of V(5).
    agent = ActorCritic(InPlace(), seed=0, n_envs=2, n_steps=20, hidden=[8])
    agent.learn(16)  # eight rows of the rollout, no update yet
    rollout = agent.rollout
    for env in range(2):
        np.testing.assert_array_equal(rollout.obs[:8, env, 0], STEPS)
        np.testing.assert_array_equal(rollout.next_obs[:8, env, 0], STEPS + 1)
    assert rollout.done[:8, 0].tolist() == [0, 0, 0, 0, 1, 0, 0, 0] and not rollout.terminated.any()

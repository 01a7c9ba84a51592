"""The tabular actor-critic's Gibbs temperature: softmax(p / T), T falling from T0 to 1 over the decay."""

from __future__ import annotations

import math

import numpy as np
import pytest

import envs  # noqa: F401  (registers RobotMaze-v0)
from agents import TabularActorCritic
from agents.tabular.actor_critic import softmax

MAZE = "RobotMaze-v0"


def test_the_temperature_falls_geometrically_to_one_and_the_policy_follows_it() -> None:
    agent = TabularActorCritic(MAZE, seed=0, temperature_start=16.0, temperature_decay_steps=1000)
    assert agent.temperature_decay == 1000
    seen = {}
    for steps in (0, 500, 1000, 1500):
        if steps:
            agent.learn(steps - agent.num_timesteps)
        assert agent.num_timesteps == steps
        seen[steps] = agent.temperature()
        s = int(np.argmax(np.ptp(agent.preferences, axis=1)))  # the state with the most spread preferences
        np.testing.assert_allclose(agent.policy(s), softmax(agent.preferences[s] / seen[steps]))
    assert seen == pytest.approx({0: 16.0, 500: 4.0, 1000: 1.0, 1500: 1.0})
    assert np.ptp(agent.preferences) > 0  # it learned something, so the policies compared were not uniform


def test_the_decay_per_state_makes_big_maps_fall_longer() -> None:
    agent = TabularActorCritic(MAZE, seed=0, temperature_start=4.0, temperature_decay_steps=100,
                               temperature_decay_per_state=10.0)  # fmt: skip
    assert agent.temperature_decay == 10 * agent.n_states  # 3,920 on the default maze's 392 states
    agent.learn(agent.temperature_decay // 2)
    assert agent.temperature() == pytest.approx(2.0)


def test_without_a_temperature_the_policy_is_the_plain_gibbs_softmax() -> None:
    agent = TabularActorCritic(MAZE, seed=3).learn(2000)
    assert agent.temperature() == 1.0
    np.testing.assert_array_equal(agent.policy(0), softmax(agent.preferences[0]))
    tempered = TabularActorCritic(MAZE, seed=3, temperature_start=8.0, temperature_decay_steps=10**6).learn(
        2000
    )
    assert not np.array_equal(tempered.preferences, agent.preferences)  # a softer policy acts otherwise
    assert math.isclose(tempered.temperature(), 8.0 ** (1 - 2000 / 10**6))


@pytest.mark.parametrize(
    ("kwargs", "says"),
    [
        ({"temperature_start": 0.5}, "temperature_start must be >= 1, got 0.5"),
        ({"temperature_decay_steps": -1}, "temperature_decay_steps must be >= 0"),
        ({"temperature_decay_per_state": -2.0}, "temperature_decay_per_state must be >= 0"),
    ],
)
def test_bad_temperatures_are_refused_by_name(kwargs: dict, says: str) -> None:
    with pytest.raises(ValueError, match=says):
        TabularActorCritic(MAZE, **kwargs)

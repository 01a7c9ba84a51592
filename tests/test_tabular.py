"""Tabular agents learn what the exact model says is optimal, and reproduce Sutton & Barto's Example 6.6."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs
from agents import (
    ExpectedSarsa,
    QLearning,
    Sarsa,
    TabularActorCritic,
    evaluate,
    make_agent,
    preset,
    preset_timesteps,
)
from agents.config import linear_schedule
from agents.tabular.actor_critic import draw, softmax
from agents.tabular.td_control import expected_value

TABULAR = ["q-learning", "sarsa", "expected-sarsa", "tabular-actor-critic"]


def greedy_return(env_id: str, policy: np.ndarray) -> float:
    """Follow a state -> action table from the start state of a deterministic env."""
    env = gym.make(env_id)
    s, _ = env.reset(seed=0)
    total, done = 0.0, False
    while not done:
        s, r, terminated, truncated, _ = env.step(int(policy[s]))
        total += float(r)
        done = terminated or truncated
    return total


@pytest.fixture(scope="module")
def maze_optimum() -> float:
    _, _, policy = envs.solve(gym.make("RobotMaze-v0"), gamma=0.99)
    return greedy_return("RobotMaze-v0", policy)


@pytest.mark.parametrize(
    ("name", "overrides"),
    [
        ("q-learning", {}),
        ("sarsa", {}),
        ("expected-sarsa", {}),
        ("tabular-actor-critic", {"credit": "plain"}),
        ("tabular-actor-critic", {"credit": "inverse"}),
        (
            "tabular-actor-critic",
            {
                "trace_decay": 0.8,
                "actor_learning_rate": 0.1,
                "critic_learning_rate": 0.1,
                "critic_positive_step": 1.0,  # the preset's 10 is for the one-step method only
                "expected_td": False,  # so is its expected TD error
            },
        ),
    ],
)
def test_reaches_the_exact_optimum_of_the_default_maze(
    name: str, overrides: dict, maze_optimum: float
) -> None:
    agent = make_agent(name, "RobotMaze-v0", seed=0, **overrides)
    budget = preset_timesteps(preset(name, "RobotMaze-v0"), agent.env)
    assert budget == 200 * 392  # the reports' budget, max(50k, 200 x states); the default maze has 392
    assert agent.hyperparameters["gamma"] == 0.99  # the optimum below is solve()'s at this gamma
    agent.learn(budget)
    assert evaluate(agent, "RobotMaze-v0", n_episodes=1) == [maze_optimum]


@pytest.mark.slow  # 10 runs x 500 episodes of two agents
def test_cliff_walking_example_6_6_sarsa_safe_path_q_learning_optimal_path() -> None:
    """S&B Example 6.6: alpha 0.5, constant epsilon 0.1, gamma 1; online returns averaged over 10 runs.

    SARSA learns the longer safe path (about -25 per episode while exploring), Q-learning the cliff-edge
    path whose exploratory falls cost it more online (about -50).
    """
    hp = {"learning_rate": 0.5, "epsilon_start": 0.1, "epsilon_decay_steps": 0, "gamma": 1.0}
    online = {}
    for cls in (Sarsa, QLearning):
        runs = []
        for seed in range(10):
            agent = cls("CliffWalking-v1", seed=seed, **hp)
            agent.learn(10**6, callback=lambda a: len(a.episode_returns) < 500)
            assert len(agent.episode_returns) == 500
            runs.append(agent.episode_returns)
        online[cls.__name__] = float(np.mean(np.asarray(runs)[:, 100:]))
    assert -35 < online["Sarsa"] < -20, online
    assert -62 < online["QLearning"] < -40, online
    assert online["Sarsa"] > online["QLearning"] + 15


def test_q_learning_learns_frozen_lake_with_slip() -> None:
    """A stochastic toy-text env: the greedy Q-table policy is as good as value iteration's."""
    env = gym.make("FrozenLake-v1")
    agent = QLearning(env, seed=1, learning_rate=0.05, epsilon_decay_steps=60_000, gamma=0.99)
    agent.learn(150_000)
    _, _, policy = envs.solve(env, gamma=0.99)
    learned = np.mean(evaluate(agent, "FrozenLake-v1", n_episodes=300, seed=0))
    optimal = np.mean(evaluate(_TablePolicy(policy), "FrozenLake-v1", n_episodes=300, seed=0))
    assert optimal > 0.6
    assert learned > optimal - 0.12


class _TablePolicy:
    """evaluate() needs only predict(): value iteration's policy table as a player."""

    def __init__(self, table: np.ndarray) -> None:
        self.table = table

    def predict(self, obs: int, deterministic: bool = True) -> int:
        return int(self.table[obs])


# ---- the pure pieces --------------------------------------------------------------------------------


def test_expected_value_under_epsilon_greedy_splits_greedy_mass_among_ties() -> None:
    # eps 0.2 over 4 actions: 0.05 each, plus 0.8 shared by the two tied maxima (0.4 each).
    q = [1.0, 3.0, 3.0, -1.0]
    assert expected_value(q, 0.2) == pytest.approx(0.05 * 1 + 0.45 * 3 + 0.45 * 3 + 0.05 * -1)
    assert expected_value(q, 0.0) == 3.0  # exactly the max: the greedy target, no rounding of shares
    assert expected_value([2.0, 5.0], 0.5) == pytest.approx(0.75 * 5 + 0.25 * 2)


def test_linear_schedule() -> None:
    assert linear_schedule(1.0, 0.1, 100, 0) == 1.0
    assert linear_schedule(1.0, 0.1, 100, 50) == pytest.approx(0.55)
    assert linear_schedule(1.0, 0.1, 100, 1000) == pytest.approx(0.1)
    assert linear_schedule(0.3, 0.1, 0, 500) == 0.3


def test_softmax_and_inverse_cdf_draw() -> None:
    p = softmax(np.array([0.0, np.log(3.0), 1000.0, 1000.0]))
    assert p == pytest.approx([0.0, 0.0, 0.5, 0.5])
    probs = np.array([0.25, 0.25, 0.5])
    assert [draw(probs, u) for u in (0.0, 0.24, 0.25, 0.49, 0.5, 0.99)] == [0, 0, 1, 1, 2, 2]


PI_RIGHT = float(softmax(np.array([-3.0, 3.0, -3.0, -3.0]))[1])  # 0.9926


@pytest.mark.parametrize(
    ("credit", "floor", "factor"),
    [("plain", 0.0, 1.0), ("inverse", 0.0, 1.0 - PI_RIGHT), ("inverse", 0.5, 0.5)],
)
def test_actor_critic_update_is_the_books_rule(credit: str, floor: float, factor: float) -> None:
    """One step by hand on the map "SG": right reaches the goal, delta = 100 + 0 - V(S) = 100.

    V(s) += alpha delta; p(s,a) += beta delta c with c = 1 ("plain") or 1 - pi(s,a) ("inverse"); with
    inverse_credit_floor (the RobotMaze preset's 1/2), max(1 - pi(s,a), floor).
    """
    agent = TabularActorCritic(
        gym.make("RobotMaze-v0", desc=["SG"]),
        seed=0,
        actor_learning_rate=0.5,
        critic_learning_rate=0.25,
        gamma=0.9,
        credit=credit,
        inverse_credit_floor=floor,
    )
    agent.preferences[0] = [-3.0, 3.0, -3.0, -3.0]
    agent.values[1] = 7.0  # the goal's value must not be bootstrapped from: its step terminates
    agent.learn(1)
    assert agent.episode_returns == [100.0]  # right was drawn (pi 0.9926)
    assert agent.values[0] == pytest.approx(0.25 * 100)
    assert agent.preferences[0, 1] == pytest.approx(3.0 + 0.5 * 100 * factor, rel=1e-12)


def _force_right(agent) -> None:
    """Make "right" the certain first action in state 0, with the next cell worth 10."""
    if isinstance(agent, TabularActorCritic):
        agent.preferences[0] = [-30.0, 30.0, -30.0, -30.0]
        agent.values[1] = 10.0
    else:
        agent.q_table[0] = [0.0, 1.0, 0.0, 0.0]
        agent.q_table[1] = 10.0


@pytest.mark.parametrize("cls", [QLearning, Sarsa, ExpectedSarsa, TabularActorCritic])
def test_truncation_bootstraps_from_the_next_state(cls: type) -> None:
    # "S.G" with a 1-step time limit: right lands on the free cell and the episode is truncated.
    # Target -1 + gamma * 10 = 4 (every action of the middle cell is worth 10).
    env = gym.make("RobotMaze-v0", desc=["S.G"], max_episode_steps=1)
    hp = {"epsilon_start": 0.0} if cls is not TabularActorCritic else {}
    agent = cls(env, seed=0, gamma=0.5, **hp)
    _force_right(agent)
    agent.learn(1)
    assert agent.episode_returns == [-1.0]
    if isinstance(agent, TabularActorCritic):
        assert agent.values[0] == pytest.approx(0.1 * 4.0)
    else:
        assert agent.q_table[0, 1] == pytest.approx(1.0 + 0.1 * (4.0 - 1.0))


@pytest.mark.parametrize("cls", [QLearning, Sarsa, ExpectedSarsa, TabularActorCritic])
def test_termination_does_not_bootstrap(cls: type) -> None:
    env = gym.make("RobotMaze-v0", desc=["SG"])
    hp = {"epsilon_start": 0.0} if cls is not TabularActorCritic else {}
    agent = cls(env, seed=0, gamma=0.5, **hp)
    _force_right(agent)
    agent.learn(1)
    assert agent.episode_returns == [100.0]
    if isinstance(agent, TabularActorCritic):
        assert agent.values[0] == pytest.approx(0.1 * 100.0)
    else:
        assert agent.q_table[0, 1] == pytest.approx(1.0 + 0.1 * (100.0 - 1.0))


@pytest.mark.parametrize("name", TABULAR)
def test_presets_are_documented(name: str) -> None:
    entry = preset(name, "RobotMaze-v0")
    assert entry["hyperparameters"] and entry["timesteps"] > 0 and entry["result"]

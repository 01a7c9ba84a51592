"""Tabular actor-critic with planning_updates: expected TD errors over an empirical model of outcomes.

Checked: planning waits for a slip (a deterministic env's tables are the plain agent's, step for step), the
expected update against a sum worked from the model, the critic against policy evaluation of the actor's own
policy on the same model, and the save against two loads and a missing model.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers RobotMaze-v0)
from agents import TabularActorCritic
from agents.tabular.actor_critic import softmax

MAZE = "RobotMaze-v0"
PLAN = {"planning_updates": 8, "initial_value": 100.0, "critic_learning_rate": 0.03}


def test_planning_waits_for_a_slip() -> None:
    plain = TabularActorCritic(MAZE, seed=0, **{**PLAN, "planning_updates": 0}).learn(3000)
    waiting = TabularActorCritic(MAZE, seed=0, **PLAN).learn(3000)
    np.testing.assert_array_equal(waiting.preferences, plain.preferences)
    np.testing.assert_array_equal(waiting.values, plain.values)
    assert not waiting._planning and len(waiting.empirical_model) > 0
    slippery = TabularActorCritic(gym.make(MAZE, slip=0.1), seed=0, **PLAN).learn(3000)
    assert slippery._planning and slippery.stochastic.any()


def test_the_expected_update_is_the_models_value_of_the_policy() -> None:
    agent = TabularActorCritic(gym.make(MAZE, slip=0.1), seed=1, **PLAN).learn(2000)
    model, n_actions = agent.empirical_model, agent.n_actions
    pair = max(model.outcomes, key=lambda p: len(model.outcomes[p]))  # a pair with several outcomes
    s, a = divmod(pair, n_actions)

    def model_q(p: int) -> float:
        outs = model.outcomes[p]
        total = sum(n for n, _ in outs.values())
        return (
            sum(r + (0.0 if key % 2 else n * 0.99 * agent.values[key // 2]) for key, (n, r) in outs.items())
            / total
        )

    pi = softmax(agent.preferences[s])
    seen = [b for b in range(n_actions) if s * n_actions + b in model.outcomes]
    value = sum(pi[b] * model_q(s * n_actions + b) for b in seen) / sum(pi[b] for b in seen)
    advantage = model_q(pair) - value
    before = agent.preferences[s, a]
    agent._expected_update(pair)
    assert agent.values[s] == pytest.approx(value, abs=1e-9)
    assert agent.preferences[s, a] - before == pytest.approx(0.1 * advantage, abs=1e-9)  # beta 0.1, plain


def test_the_critic_converges_to_the_actors_value_on_the_model() -> None:
    """Sweeping the expected update over every seen pair with the actor held still is policy evaluation."""
    agent = TabularActorCritic(gym.make(MAZE, slip=0.1), seed=2, **PLAN).learn(4000)
    agent.config.actor_learning_rate = 1e-300  # the actor held still: the critic alone moves
    pairs = list(agent.empirical_model.pairs)
    for _ in range(3000):
        before = agent.values.copy()
        for pair in pairs:
            agent._expected_update(pair)
        if np.abs(agent.values - before).max() < 1e-9:
            break
    # the fixed point: V(s) = sum_b pi(b|s) Q_model(s, b) over seen b, in every state planned
    states = sorted({p // agent.n_actions for p in pairs})
    for s in states[:20]:
        pi = softmax(agent.preferences[s])
        total, mass = 0.0, 0.0
        for b in range(agent.n_actions):
            outs = agent.empirical_model.outcomes.get(s * agent.n_actions + b)
            if outs is None:
                continue
            n_b = sum(n for n, _ in outs.values())
            q = sum(r + (0.0 if k % 2 else n * 0.99 * agent.values[k // 2]) for k, (n, r) in outs.items())
            total += pi[b] * q / n_b
            mass += pi[b]
        assert agent.values[s] == pytest.approx(total / mass, abs=1e-6)


def test_two_loads_of_one_save_plan_alike(tmp_path) -> None:
    agent = TabularActorCritic(gym.make(MAZE, slip=0.1), seed=3, **PLAN).learn(3000)
    agent.save(tmp_path / "s")
    assert (tmp_path / "s" / "model.npz").is_file()
    a, b = (TabularActorCritic.load(tmp_path / "s", env=gym.make(MAZE, slip=0.1)) for _ in range(2))
    assert a._planning and a.empirical_model.outcomes == agent.empirical_model.outcomes
    a.learn(2000)
    b.learn(2000)
    np.testing.assert_array_equal(a.preferences, b.preferences)
    np.testing.assert_array_equal(a.values, b.values)
    again = TabularActorCritic(gym.make(MAZE, slip=0.1), seed=3, **PLAN).learn(3000)
    np.testing.assert_array_equal(again.preferences, agent.preferences)  # same seed, same tables
    (tmp_path / "s" / "model.npz").unlink()
    with pytest.raises(ValueError, match=r"model\.npz is missing"):
        TabularActorCritic.load(tmp_path / "s")


def test_planning_refuses_traces_and_negative_counts() -> None:
    with pytest.raises(ValueError, match="planning_updates 4 needs trace_decay 0"):
        TabularActorCritic(MAZE, planning_updates=4, trace_decay=0.5)
    with pytest.raises(ValueError, match="planning_updates must be >= 0"):
        TabularActorCritic(MAZE, planning_updates=-1)

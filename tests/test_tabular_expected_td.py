"""Tabular actor-critic with expected_td: a slipped pair's TD error is its mean over the counted outcomes.

Checked: the same tables as without it where nothing slips (slip 0), the update against a sum worked from
the model by hand (critic_positive_step on a positive error of a pair that has slipped too), the save with
its model, refused settings, and a map where the option is what reaches the goal.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs
from agents import TabularActorCritic, make_agent
from agents.tabular.actor_critic import softmax

MAZE = "RobotMaze-v0"
PRESET = {"initial_value": 100.0, "critic_learning_rate": 0.03, "critic_positive_step": 10.0}


def test_where_nothing_slips_the_tables_are_the_sample_agents_bit_for_bit() -> None:
    plain = TabularActorCritic(MAZE, seed=0, **PRESET).learn(4000)
    expected = TabularActorCritic(MAZE, seed=0, expected_td=True, **PRESET).learn(4000)
    np.testing.assert_array_equal(expected.preferences, plain.preferences)
    np.testing.assert_array_equal(expected.values, plain.values)
    assert all(len(outs) == 1 for outs in expected.empirical_model.outcomes.values())


def test_a_slipped_pairs_update_is_the_models_mean_error() -> None:
    agent = TabularActorCritic(gym.make(MAZE, slip=0.1), seed=1, expected_td=True, **PRESET).learn(30_000)
    model, n_actions = agent.empirical_model, agent.n_actions
    checked = {True: 0, False: 0}  # by the sign of the error
    for pair in sorted(model.outcomes, key=lambda p: -len(model.outcomes[p])):
        outs = model.outcomes[pair]
        if len(outs) < 2:
            break
        s, a = divmod(pair, n_actions)
        key, (n, reward_sum) = next(iter(outs.items()))  # replay one of its outcomes as a new step
        s2, terminated = divmod(key, 2)
        reward = reward_sum / n
        agent.empirical_model.add(s, a, reward, s2, bool(terminated))
        total = sum(count for count, _ in outs.values())
        q = sum(r + (0.0 if k % 2 else count * 0.99 * agent.values[k // 2]) for k, (count, r) in outs.items())
        delta = q / total - agent.values[s]
        v_before, p_before = agent.values[s], agent.preferences[s, a]
        agent._sample_update(s, a, softmax(agent.preferences[s]), reward, s2, bool(terminated))
        step = 0.03 * (10.0 if delta > 0 else 1.0)  # the expectile on every pair, slipped or not
        assert agent.values[s] - v_before == pytest.approx(step * delta, abs=1e-9)
        assert agent.preferences[s, a] - p_before == pytest.approx(0.1 * delta, abs=1e-9)  # plain credit
        checked[delta > 0] += 1
    assert checked[True] and checked[False], checked


def test_the_save_keeps_the_model_and_a_save_without_it_is_refused(tmp_path) -> None:
    agent = TabularActorCritic(gym.make(MAZE, slip=0.1), seed=3, expected_td=True).learn(3000)
    agent.save(tmp_path / "s")
    a, b = (TabularActorCritic.load(tmp_path / "s", env=gym.make(MAZE, slip=0.1)) for _ in range(2))
    assert a.empirical_model.outcomes == agent.empirical_model.outcomes and not a._planning
    a.learn(2000)
    b.learn(2000)
    np.testing.assert_array_equal(a.preferences, b.preferences)  # the model came back whole, twice alike
    assert not np.array_equal(a.preferences, agent.preferences)  # and it learned on from the save
    (tmp_path / "s" / "model.npz").unlink()
    with pytest.raises(ValueError, match=r"model\.npz is missing: the save has expected_td"):
        TabularActorCritic.load(tmp_path / "s")


def test_expected_td_refuses_traces() -> None:
    with pytest.raises(ValueError, match="expected_td needs trace_decay 0"):
        TabularActorCritic(MAZE, expected_td=True, trace_decay=0.5)


@pytest.mark.slow
def test_it_reaches_the_goal_where_the_sample_error_loops() -> None:
    """Tuning map 14 (4x5, no power, slip 0.1; round 6's trace): the preset bumps a wall beside the goal."""
    env = gym.make(MAZE, slip=0.1, random_map=[4, 5], map_seed=14)
    v_star = envs.solve(env, gamma=0.99)[0][env.unwrapped.start_state]
    found = {}
    for expected_td in (False, True):
        agent = make_agent("tabular-actor-critic", env, seed=14, expected_td=expected_td).learn(50_000)
        greedy = agent.predict(np.arange(env.observation_space.n), deterministic=True)
        found[expected_td] = envs.policy_evaluation(env, greedy, gamma=0.99)[env.unwrapped.start_state]
    assert found[True] >= 0.99 * v_star > found[False] + 10, (found, v_star)

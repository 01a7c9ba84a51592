"""Tabular TD control with replay_expected: Dyna-Q's planning with expected updates over counted outcomes.

The model is checked against the maze's own P, an expected update against a sum worked by hand, the table
against value iteration on the same model, and the save against two loads and damaged files.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers RobotMaze-v0)
from agents import ExpectedSarsa, QLearning
from agents.tabular.model import EmpiricalModel

MAZE = "RobotMaze-v0"
EXPECTED = {"replay_updates": 8, "replay_expected": True}


def test_the_model_counts_what_the_env_gave() -> None:
    env = gym.make(MAZE, slip=0.1)
    agent = QLearning(env, seed=0, **EXPECTED).learn(3000)
    assert agent.replay_buffer is None
    base, model = env.unwrapped, agent.empirical_model
    assert sum(n for outs in model.outcomes.values() for n, _ in outs.values()) == 3000
    assert len(model.pairs) == len(set(model.pairs)) == len(model.outcomes)
    for pair, outs in model.outcomes.items():
        s, a = divmod(pair, agent.n_actions)
        allowed = {(s2, bool(t)): r for _, s2, r, t in base.P[s][a]}
        for key, (n, reward_sum) in outs.items():
            s2, terminated = divmod(key, 2)
            assert (s2, bool(terminated)) in allowed
            assert reward_sum == pytest.approx(n * allowed[s2, bool(terminated)])
    assert any(len(outs) > 1 for outs in model.outcomes.values())  # slip gave some pair two outcomes


@pytest.mark.parametrize("cls", [QLearning, ExpectedSarsa])
def test_an_expected_update_is_the_mean_over_the_counted_outcomes(cls: type) -> None:
    agent = cls(MAZE, seed=1, epsilon_start=0.2, epsilon_end=0.2, **EXPECTED)
    agent.q_table[:] = np.arange(agent.q_table.size, dtype=float).reshape(agent.q_table.shape) % 7
    model = agent.empirical_model
    for reward, s2, terminated in [(-1.0, 3, False), (-1.0, 3, False), (-100.0, 4, True), (1.0, 5, False)]:
        model.add(2, 1, reward, s2, terminated)
    pair = 2 * agent.n_actions + 1
    agent._expected_update(pair)

    def x(s2: int) -> float:  # the target's X(s'), worked out here rather than by the agent
        row = agent.q_table[s2]
        if cls is QLearning:
            return float(row.max())
        probs = np.full(len(row), 0.2 / len(row))
        probs[row == row.max()] += 0.8 / (row == row.max()).sum()
        return float(probs @ row)

    want = (2 * (-1.0 + 0.99 * x(3)) + (-100.0) + (1.0 + 0.99 * x(5))) / 4
    assert agent.q_table[2, 1] == pytest.approx(want)


def test_the_table_is_value_iteration_on_its_own_model() -> None:
    """With enough planning the seen pairs' values are the empirical model's fixed point."""
    env = gym.make(MAZE, slip=0.1)
    agent = QLearning(env, seed=2, replay_updates=32, replay_expected=True).learn(20_000)
    q = agent.q_table.copy()  # unseen pairs keep their (optimistic) values in both
    for _ in range(5000):
        new = q.copy()
        for pair, outs in agent.empirical_model.outcomes.items():
            total = sum(n for n, _ in outs.values())
            value = sum(r + (0 if key % 2 else n * 0.99 * q[key // 2].max()) for key, (n, r) in outs.items())
            new[divmod(pair, agent.n_actions)] = value / total
        done = np.abs(new - q).max() < 1e-10
        q = new
        if done:
            break
    assert np.abs(agent.q_table - q).max() < 0.1  # sample replay is 19 off here


def test_two_loads_of_one_save_plan_alike(tmp_path) -> None:
    env = gym.make(MAZE, slip=0.1)
    agent = QLearning(env, seed=3, **EXPECTED).learn(3000)
    agent.save(tmp_path / "s")
    assert (tmp_path / "s" / "model.npz").is_file() and not (tmp_path / "s" / "replay.npz").exists()
    a, b = (QLearning.load(tmp_path / "s", env=gym.make(MAZE, slip=0.1)) for _ in range(2))
    assert (
        a.empirical_model.pairs == agent.empirical_model.pairs
        and a.empirical_model.outcomes == agent.empirical_model.outcomes
    )
    a.learn(2000)
    b.learn(2000)
    np.testing.assert_array_equal(a.q_table, b.q_table)
    assert a.empirical_model.outcomes == b.empirical_model.outcomes and a.episode_returns == b.episode_returns
    again = QLearning(gym.make(MAZE, slip=0.1), seed=3, **EXPECTED).learn(3000)
    np.testing.assert_array_equal(again.q_table, agent.q_table)  # same seed, same table


def test_a_damaged_model_fails_to_load(tmp_path) -> None:
    QLearning(gym.make(MAZE, slip=0.1), seed=4, **EXPECTED).learn(500).save(tmp_path / "s")
    path = tmp_path / "s" / "model.npz"
    good = dict(np.load(path))
    path.unlink()
    with pytest.raises(ValueError, match=r"model\.npz is missing"):
        QLearning.load(tmp_path / "s")
    path.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="corrupt"):
        QLearning.load(tmp_path / "s")
    for name, bad, message in [
        ("pair", np.full_like(good["pair"], 10**6), "outside"),
        ("count", np.zeros_like(good["count"]), "count below 1"),
        ("outcome", good["outcome"][:-1], "differ in length"),
    ]:
        np.savez(path, **{**good, name: bad})
        with pytest.raises(ValueError, match=message):
            QLearning.load(tmp_path / "s")


def test_an_empty_model_saves_and_loads() -> None:
    model = EmpiricalModel(4)
    state = model.state()
    again = EmpiricalModel(4)
    again.set_state(state, n_states=10)
    assert again.pairs == [] and again.outcomes == {}


def test_stochastic_only_expected_replay_leaves_a_deterministic_env_alone() -> None:
    plain = QLearning(MAZE, seed=5).learn(3000)
    waiting = QLearning(MAZE, seed=5, replay_stochastic_only=True, **EXPECTED).learn(3000)
    np.testing.assert_array_equal(waiting.q_table, plain.q_table)
    np.testing.assert_array_equal(waiting.visits, plain.visits)

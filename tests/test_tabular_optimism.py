"""Tabular TD control with model_optimism: the behaviour acts on the most hopeful model near the counts.

The hopeful target is checked against sums worked by hand (MBIE's mass shift), the agent against what it
must keep apart (the behaviour's table and the plain one that predict and the targets use), and the save.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers RobotMaze-v0)
from agents import ExpectedSarsa, QLearning, Sarsa
from agents.tabular.model import EmpiricalModel

MAZE = "RobotMaze-v0"
HOPEFUL = {"replay_updates": 8, "replay_expected": True, "model_optimism": 1.0}
GAMMA = 0.99


def mined_pair() -> EmpiricalModel:
    """Pair 0 (state 0, action 0): 2 tries slipped into a mine, 2 went on to state 3."""
    model = EmpiricalModel(4)
    for reward, s2, terminated in [(-100.0, 5, True), (-1.0, 3, False), (-100.0, 5, True), (-1.0, 3, False)]:
        model.add(0, 0, reward, s2, terminated)
    return model


def test_the_best_outcome_takes_mass_from_the_worst() -> None:
    """n = 4, c = 1: min(1, 1 / 2) / 2 of the mass, one count's worth, moves from the mine to state 3."""
    go_on = -1.0 + GAMMA * 84.0
    hopeful = mined_pair().optimistic_target(0, GAMMA, lambda s2: 84.0, 1.0)
    assert hopeful == pytest.approx((1 * -100.0 + 3 * go_on) / 4)
    plain = mined_pair().expected_target(0, GAMMA, lambda s2: 84.0)
    assert plain == pytest.approx((2 * -100.0 + 2 * go_on) / 4)
    assert mined_pair().optimistic_target(0, GAMMA, lambda s2: 84.0, 0.0) == pytest.approx(plain)


def test_at_most_half_the_mass_moves_and_the_worst_goes_first() -> None:
    model = EmpiricalModel(4)
    for reward, s2, terminated in [(-100.0, 5, True)] * 3 + [(-1.0, 3, False)] * 2 + [(-1.0, 6, False)] * 3:
        model.add(0, 0, reward, s2, terminated)
    values = {3: 50.0, 6: 10.0}
    to_3, to_6 = -1.0 + GAMMA * 50.0, -1.0 + GAMMA * 10.0
    # c = 100: the radius is 1, half the 8 counts move: the mine's 3 and one of state 6's
    hopeful = model.optimistic_target(0, GAMMA, values.__getitem__, 100.0)
    assert hopeful == pytest.approx((2 * to_6 + 6 * to_3) / 8)
    # one outcome: no other to take from
    single = EmpiricalModel(4)
    single.add(1, 2, -1.0, 3, False)
    assert single.optimistic_target(6, GAMMA, values.__getitem__, 100.0) == pytest.approx(to_3)


def test_optimism_needs_the_expected_model() -> None:
    with pytest.raises(ValueError, match="model_optimism needs replay_updates > 0 and replay_expected"):
        QLearning(MAZE, model_optimism=1.0)
    with pytest.raises(ValueError, match="model_optimism needs"):
        QLearning(MAZE, model_optimism=1.0, replay_updates=8)
    with pytest.raises(ValueError, match="model_optimism"):
        QLearning(MAZE, model_optimism=-1.0, **{k: v for k, v in HOPEFUL.items() if k != "model_optimism"})


@pytest.mark.parametrize("cls", [QLearning, Sarsa, ExpectedSarsa])
def test_the_behaviour_is_hopeful_and_the_plain_table_is_untouched(cls: type) -> None:
    """The same seed with and without optimism: the plain table obeys the same updates, on other data."""
    env = gym.make(MAZE, slip=0.1)
    greedy = {"epsilon_start": 0.0, "epsilon_end": 0.0}
    agent = cls(env, seed=3, initial_value=100.0, **greedy, **HOPEFUL).learn(4000)
    assert agent._replaying
    tried = agent.explore_table < 100.0
    # a tried pair's hopeful value lies at or above its plain one, and below initial_value
    assert (agent.explore_table[tried] >= agent.q_table[tried] - 1e-9).all()
    assert (agent.explore_table[tried] > agent.q_table[tried] + 1e-6).any()
    # predict reads the plain table
    states = np.arange(agent.n_states)
    np.testing.assert_array_equal(agent.predict(states, deterministic=True), agent.q_table.argmax(axis=1))
    # the greedy behaviour reads the hopeful one: where they disagree, it follows explore_table
    top = agent.explore_table.max(axis=1, keepdims=True)
    unique = (agent.explore_table == top).sum(axis=1) == 1
    s = int(np.flatnonzero(unique & (agent.explore_table.argmax(1) != agent.q_table.argmax(1)))[0])
    assert agent._behaviour(s) == int(agent.explore_table[s].argmax())


def test_same_seed_same_tables_and_two_loads_learn_alike(tmp_path) -> None:
    env = gym.make(MAZE, slip=0.1)
    agent = ExpectedSarsa(env, seed=8, initial_value=100.0, **HOPEFUL).learn(3000)
    again = ExpectedSarsa(env, seed=8, initial_value=100.0, **HOPEFUL).learn(3000)
    np.testing.assert_array_equal(agent.explore_table, again.explore_table)
    agent.save(tmp_path / "s")
    first, second = (ExpectedSarsa.load(tmp_path / "s", env=gym.make(MAZE, slip=0.1)) for _ in range(2))
    np.testing.assert_array_equal(first.explore_table, agent.explore_table)
    assert first._replaying
    first.learn(1500)
    second.learn(1500)
    np.testing.assert_array_equal(first.q_table, second.q_table)
    np.testing.assert_array_equal(first.explore_table, second.explore_table)


def test_a_save_from_before_optimism_loads_with_its_plain_values(tmp_path) -> None:
    """A tables.npz without explore_table (older versions): the hopeful values start from the plain ones."""
    env = gym.make(MAZE, slip=0.1)
    agent = ExpectedSarsa(env, seed=2, initial_value=100.0, **HOPEFUL).learn(1000)
    agent.save(tmp_path / "s")
    tables = dict(np.load(tmp_path / "s" / "tables.npz"))
    del tables["explore_table"]
    np.savez(tmp_path / "s" / "tables.npz", **tables)
    loaded = ExpectedSarsa.load(tmp_path / "s", env=env)
    np.testing.assert_array_equal(loaded.explore_table, agent.q_table)
    assert loaded.explore_table is not loaded.q_table


def test_a_deterministic_env_never_sees_the_hopeful_table_before_replay() -> None:
    """With replay_stochastic_only the hopeful values wait for replay: at slip 0 every step is as without."""
    wait = {**HOPEFUL, "replay_stochastic_only": True}
    plain = QLearning(MAZE, seed=6, initial_value=100.0).learn(3000)
    hopeful = QLearning(MAZE, seed=6, initial_value=100.0, **wait).learn(3000)
    assert not hopeful._replaying
    np.testing.assert_array_equal(hopeful.q_table, plain.q_table)
    slippery = QLearning(gym.make(MAZE, slip=0.1), seed=6, initial_value=100.0, **wait).learn(3000)
    assert slippery._replaying and (slippery.explore_table != slippery.q_table).any()


def test_a_greedy_sarsas_replayed_target_takes_the_hopeful_behaviours_next_action() -> None:
    """At epsilon 0 SARSA skipped the draw of a replayed target's next action and took max Q(s', .), the
    greedy action of the plain table; with model_optimism the behaviour is greedy on the hopeful table, so
    the target was Q-learning's where it must be Q(s', a') of the action the behaviour takes (as at any
    epsilon above 0, and as the env step's own target)."""
    env = gym.make(MAZE, slip=0.1)
    greedy = {"epsilon_start": 0.0, "epsilon_end": 0.0}
    agent = Sarsa(env, seed=3, initial_value=100.0, **greedy, **HOPEFUL).learn(4000)
    assert agent._replaying
    top = agent.explore_table.max(axis=1, keepdims=True)
    unique = (agent.explore_table == top).sum(axis=1) == 1
    apart = np.flatnonzero(unique & (agent.explore_table.argmax(1) != agent.q_table.argmax(1)))
    assert len(apart) > 0
    for s in apart[:5].tolist():
        taken = agent._behaviour(s)
        assert taken == int(agent.explore_table[s].argmax())
        assert agent._bootstrap(s) == agent.q_table[s, taken] < agent.q_table[s].max()

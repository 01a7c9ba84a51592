"""Tabular TD control with replay_updates: past transitions updated again, saved with the tables.

Replay is Dyna-Q's planning with the sample model (Sutton & Barto 8.2): the buffer's transitions are samples
of the env's P(.|s, a), so an off-policy target may use them again. bench/tabular_study.md has what it
does at slip 0.1.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs
from agents import ExpectedSarsa, QLearning, Sarsa, make_agent
from agents.tabular.td_control import SEVERAL

MAZE = "RobotMaze-v0"
OPTIMISM_ONLY = {"epsilon_start": 0.0, "epsilon_decay_steps": 0, "epsilon_decay_per_state": 0.0}
ROUND_7 = {"epsilon_decay_steps": 15000, "epsilon_decay_per_state": 50}
"""The epsilon decay of the TD presets before round 11 (Expected SARSA) and round 13 (SARSA, Q-learning)."""


def test_every_step_adds_one_transition_and_that_many_replayed_updates() -> None:
    agent = QLearning(MAZE, seed=0, replay_updates=3).learn(500)
    assert len(agent.replay_buffer) == 500
    assert int(agent.visits.sum()) == 500 * (1 + 3)  # each replayed update counts as a visit
    plain = QLearning(MAZE, seed=0).learn(500)
    assert plain.replay_buffer is None and int(plain.visits.sum()) == 500


def test_the_buffer_holds_what_the_env_gave() -> None:
    agent = ExpectedSarsa(MAZE, seed=1, replay_updates=1, replay_buffer_size=50).learn(120)
    buf = agent.replay_buffer
    assert len(buf) == 50 and buf.pos == 120 % 50  # the oldest 70 were overwritten
    base = gym.make(MAZE).unwrapped
    for s, a, r, s2, t in zip(buf.obs, buf.actions, buf.rewards, buf.next_obs, buf.terminated, strict=True):
        outcomes = {(int(n), float(rew), bool(term)) for _, n, rew, term in base.P[int(s)][int(a)]}
        assert (int(s2), float(r), bool(t)) in outcomes


def test_negative_replay_is_refused() -> None:
    with pytest.raises(ValueError, match="replay_updates must be >= 0"):
        QLearning(MAZE, replay_updates=-1)


def test_a_replayed_sarsa_target_draws_its_next_action_from_todays_policy() -> None:
    uniform = Sarsa(MAZE, seed=0, epsilon_start=1.0, epsilon_decay_steps=0)  # epsilon 1 throughout
    uniform.q_table[5] = [1.0, 2.0, 3.0, 4.0]
    draws = [uniform._bootstrap(5, None) for _ in range(4000)]
    assert all(900 < draws.count(q) < 1100 for q in (1.0, 2.0, 3.0, 4.0))  # each action a quarter
    assert uniform._bootstrap(5, 0) == 1.0  # the env step's own target: the next action it will take
    greedy = Sarsa(MAZE, seed=0, epsilon_start=0.0, epsilon_end=0.0, epsilon_decay_steps=0)
    greedy.q_table[5] = [1.0, 4.0, 3.0, 4.0]
    assert {greedy._bootstrap(5, None) for _ in range(50)} == {4.0}  # greedy: the max, whichever tie


@pytest.mark.parametrize("expected", [False, True])
def test_sarsa_replays_with_its_policy_of_the_moment(expected: bool) -> None:
    """SARSA replays: on the default maze, exploring by optimism alone (epsilon 0, so a replayed target is
    greedy), it reaches the optimum in 2,000 steps with 8 replays a step (seeds 0-4 alike), and not
    without (4,000 needed)."""
    env = gym.make(MAZE)
    base = env.unwrapped
    v_star = envs.solve(env, gamma=0.99)[0][base.start_state]

    def gap(**overrides: object) -> float:
        agent = make_agent("sarsa", env, seed=0, **OPTIMISM_ONLY, **overrides).learn(2000)
        greedy = np.asarray(agent.predict(np.arange(base.observation_space.n), deterministic=True))
        return float(v_star - envs.policy_evaluation(env, greedy, gamma=0.99)[base.start_state])

    assert gap(replay_updates=8, replay_expected=expected, replay_stochastic_only=False) == pytest.approx(
        0.0, abs=1e-9
    )
    assert gap(replay_updates=0) > 1.0
    replaying = Sarsa(MAZE, seed=0, replay_updates=3, replay_expected=expected).learn(200)
    # sample updates count as visits; expected ones (the env step's own too, replaying from the start) do not
    assert int(replaying.visits.sum()) == (0 if expected else 200 * 4)


def test_two_loads_of_one_save_replay_alike(tmp_path) -> None:
    QLearning(MAZE, seed=2, replay_updates=4).learn(3000).save(tmp_path / "s")
    assert (tmp_path / "s" / "replay.npz").is_file()
    a = QLearning.load(tmp_path / "s")
    assert len(a.replay_buffer) == 3000
    b = QLearning.load(tmp_path / "s")
    a.learn(2000)
    b.learn(2000)
    np.testing.assert_array_equal(a.q_table, b.q_table)
    np.testing.assert_array_equal(a.replay_buffer.obs, b.replay_buffer.obs)
    assert a.episode_returns == b.episode_returns


def test_a_save_without_its_replay_buffer_fails_to_load(tmp_path) -> None:
    QLearning(MAZE, seed=3, replay_updates=2).learn(400).save(tmp_path / "s")
    (tmp_path / "s" / "replay.npz").unlink()
    with pytest.raises(ValueError, match=r"replay\.npz is missing"):
        QLearning.load(tmp_path / "s")
    (tmp_path / "s" / "replay.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="corrupt"):
        QLearning.load(tmp_path / "s")


def test_same_seed_same_replayed_tables() -> None:
    a = QLearning(MAZE, seed=5, replay_updates=2).learn(2000)
    b = QLearning(MAZE, seed=5, replay_updates=2).learn(2000)
    np.testing.assert_array_equal(a.q_table, b.q_table)


def test_stochastic_only_replay_waits_for_a_second_outcome(tmp_path) -> None:
    """On the deterministic default maze it changes nothing; with slip it starts once a slip is seen."""
    plain = QLearning(MAZE, seed=4).learn(3000)
    waiting = QLearning(MAZE, seed=4, replay_updates=8, replay_stochastic_only=True).learn(3000)
    np.testing.assert_array_equal(waiting.q_table, plain.q_table)
    assert len(waiting.replay_buffer) == 3000 and not (waiting.outcomes == SEVERAL).any()

    slippery = gym.make(MAZE, slip=0.1)
    agent = QLearning(slippery, seed=4, replay_updates=8, replay_stochastic_only=True).learn(3000)
    assert (agent.outcomes == SEVERAL).any()
    replayed = int(agent.visits.sum()) - 3000
    assert 0 < replayed < 3000 * 8 and replayed % 8 == 0  # replaying since the first slip, 8 a step
    agent.save(tmp_path / "s")
    loaded = QLearning.load(tmp_path / "s", env=slippery)
    np.testing.assert_array_equal(loaded.outcomes, agent.outcomes)
    before = int(loaded.visits.sum())
    loaded.learn(10)
    assert int(loaded.visits.sum()) == before + 10 * 9  # still replaying after the load


@pytest.mark.slow  # the study's budget of 50k steps, replaying 32 a step (about 10 s a run)
@pytest.mark.parametrize(
    ("name", "map_seed", "size", "learns", "misses"),
    [
        # round 7: sample replay within 1 %, no replay not (113 against 95 of report maps 1720-1839), on
        # round 7's schedule (ROUND_7)
        ("q-learning", 1725, [4, 5], {"replay_expected": False, **ROUND_7}, {"replay_updates": 0, **ROUND_7}),
        # round 8: the preset's expected replay reaches V*, where sample replay loops (17.4 against 33.5)
        ("q-learning", 1771, [5, 10], {}, {"replay_expected": False}),
        # round 9: SARSA's replay (88 against 48 of report maps 2200-2319); 42.8 short with optimism alone
        ("sarsa", 2302, [4, 6], {}, {**OPTIMISM_ONLY, "replay_updates": 0}),
        # round 9: Expected SARSA's epsilon 1 -> 0 finds what optimism alone (rule X2) misses by 20.8
        ("expected-sarsa", 2476, [6, 4], {}, {**OPTIMISM_ONLY, "replay_stochastic_only": True}),
        # round 11: epsilon 1 -> 0 over max(45k, 150 x states); round 9's max(15k, 50 x states) is 8.8 % short
        ("expected-sarsa", 2543, [10, 4], {}, ROUND_7),
        # round 13: SARSA on that schedule (report map 2687; the old one is 4.84 short, 1 % is 0.50)
        ("sarsa", 2687, [5, 8], {}, ROUND_7),
        # round 13: Q-learning too (tuning map 804, one of 12 of 760-919 only it has; the old one 2.92 short)
        ("q-learning", 804, [10, 5], {}, ROUND_7),
    ],
)
def test_replay_learns_what_less_replay_misses_at_slip(
    name: str, map_seed: int, size: list[int], learns: dict, misses: dict
) -> None:
    """Report maps at slip 0.1, the preset with the overrides: within 1 % of V* or not."""
    env = gym.make(MAZE, random_map=size, map_seed=map_seed, slip=0.1)
    base = env.unwrapped
    v_star = envs.solve(env, gamma=0.99)[0][base.start_state]

    def gap(**overrides: object) -> float:
        agent = make_agent(name, env, seed=map_seed, **overrides).learn(50_000)
        greedy = np.asarray(agent.predict(np.arange(base.observation_space.n), deterministic=True))
        return float(v_star - envs.policy_evaluation(env, greedy, gamma=0.99)[base.start_state])

    assert gap(**learns) <= 0.01 * abs(v_star)
    assert gap(**misses) > 0.01 * abs(v_star)

"""Hand-checked updates that the learning tests do not pin down: each test names the bug it catches.

Found by mutation testing (session 40: a mutant of each that the suite let through); every case is a small
map and one or two env steps, worked out in its docstring.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import envs
from agents import ExpectedSarsa, Sarsa, TabularActorCritic
from envs.maps import MOVES

UP, RIGHT, DOWN, LEFT = 0, 1, 2, 3


class ActionLog(gym.Wrapper):
    """Records every action the agent sends to the env (a real wrapper around the real maze)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.actions: list[int] = []

    def step(self, action: Any) -> Any:
        self.actions.append(int(action))
        return self.env.step(action)


def test_expected_sarsa_takes_the_expectation_under_the_current_epsilon() -> None:
    """Catches Expected SARSA's target using epsilon_start (or epsilon_end) instead of today's epsilon.

    "S.G" with a one-step time limit; every row of Q is [0, 4, 0, 0]. At the update the step counter is 500
    of a 1.0 -> 0.0 decay over 1000 steps, so epsilon is 0.5 and E[Q(s', .)] = 0.5 * 4 + 0.5 * 1 = 2.5
    (epsilon_start would give 1, epsilon_end 4). Whatever action was taken, r = -1 and s' has the same row,
    so with alpha 1 and gamma 0.5 the taken entry becomes -1 + 0.5 * 2.5 = 0.25.
    """
    env = gym.make("RobotMaze-v0", desc=["S.G"], max_episode_steps=1)
    agent = ExpectedSarsa(
        env, seed=900, learning_rate=1.0, gamma=0.5, epsilon_start=1.0, epsilon_end=0.0,
        epsilon_decay_steps=1000,
    )  # fmt: skip
    agent.q_table[:] = [0.0, 4.0, 0.0, 0.0]
    agent.num_timesteps = 499
    before = agent.q_table.copy()
    agent.learn(1)
    assert agent.epsilon == pytest.approx(0.5)
    changed = np.argwhere(agent.q_table != before)
    assert changed.tolist() == [[0, int(np.argwhere(agent.q_table[0] != before[0])[0, 0])]]
    assert agent.q_table[tuple(changed[0])] == pytest.approx(0.25)


def test_sarsa_takes_the_next_action_its_update_bootstrapped_from() -> None:
    """Catches SARSA drawing a fresh action at s' instead of taking the a' its target used (S&B 6.4).

    Epsilon 1 (uniform actions), alpha 1, gamma 1 on the open 3x3 maze, every row of Q = [1, 11, 21, 31].
    The first step (never terminal: the goal is 4 steps away) sets Q(s, a) = -1 + Q(s', a') = 10 a', which
    names a'; the second action sent to the env must be that a'. Ten seeds: a fresh draw matches 1 in 4.
    """
    for seed in range(904, 914):
        env = ActionLog(gym.make("RobotMaze-v0", desc=["S..", "...", "..G"]))
        agent = Sarsa(env, seed=seed, learning_rate=1.0, gamma=1.0, epsilon_start=1.0, epsilon_decay_steps=0)
        agent.q_table[:] = 10.0 * np.arange(4) + 1.0
        agent.learn(1)
        s, a = 0, env.actions[0]  # the start is state 0: no powers, top-left cell
        bootstrapped = agent.q_table[s, a] / 10.0
        assert bootstrapped == round(bootstrapped)
        agent.learn(1)
        assert env.actions[1] == round(bootstrapped), seed


def _one_episode_right(seed: int, gamma: float, critic_learning_rate: float) -> TabularActorCritic:
    """The actor-critic on "S.G" with right certain (preferences +-30), lambda 0.5, after its first episode:
    right, right, -1 + 100."""
    agent = TabularActorCritic(
        gym.make("RobotMaze-v0", desc=["S.G"]), seed=seed, trace_decay=0.5, gamma=gamma,
        actor_learning_rate=0.1, critic_learning_rate=critic_learning_rate,
    )  # fmt: skip
    agent.preferences[:] = [-30.0, 30.0, -30.0, -30.0]
    agent.learn(2)
    assert agent.episode_returns == [99.0]
    return agent


def test_actor_traces_start_at_zero_in_every_episode() -> None:
    """Catches eligibility traces carried over from the previous episode (the reset at an episode's start).

    "S.G", right certain (preferences +-30), lambda 0.5. Episode 1 visits cells 0 and 1; episode 2's first
    step is in cell 0, so nothing of cell 1 may change then: a leftover trace of (1, right) would move it.
    """
    agent = _one_episode_right(seed=902, gamma=0.9, critic_learning_rate=0.1)
    p1, v1 = agent.preferences[1].copy(), float(agent.values[1])
    agent.learn(1)  # episode 2, first step: cell 0 to cell 1, delta = -1 + 0.9 V(1) - V(0) != 0
    assert agent.preferences[0, RIGHT] != 30.0
    np.testing.assert_array_equal(agent.preferences[1], p1)
    assert agent.values[1] == v1


def test_traces_decay_by_gamma_times_lambda() -> None:
    """Catches traces decaying by lambda alone (the book's e <- gamma lambda e, S&B 7.7).

    "S.G", right certain, alpha 0.5, gamma 0.5, lambda 0.5, V = 0. Step 1 (cell 0 -> 1, r -1): delta -1,
    V(0) = -0.5. Step 2 (cell 1 -> goal, r 100, terminal): delta 100; the trace of cell 0 is
    gamma lambda alpha = 0.125, so V(0) = -0.5 + 12.5 = 12 (lambda alone: 0.25, V(0) = 24.5).
    """
    agent = _one_episode_right(seed=903, gamma=0.5, critic_learning_rate=0.5)
    assert agent.values[0] == pytest.approx(12.0)
    assert agent.values[1] == pytest.approx(50.0)


def test_the_actor_critics_deterministic_prediction_is_the_argmax() -> None:
    """Catches predict(deterministic=True) sampling the Gibbs policy (evaluate and the exact check use it).

    Preferences [0, 0.1, 0, 0]: pi(right) is only 0.27, so 200 samples would almost never all be right."""
    agent = TabularActorCritic(gym.make("RobotMaze-v0", desc=["S.G"]), seed=905)
    agent.preferences[:] = [0.0, 0.1, 0.0, 0.0]
    states = np.zeros(200, np.int64)
    assert agent.predict(states, deterministic=True).tolist() == [RIGHT] * 200
    assert set(agent.predict(states, deterministic=False).tolist()) == {UP, RIGHT, DOWN, LEFT}


def _steps_from(desc: list[str], source: str) -> dict[tuple[int, int], int]:
    """BFS steps from the cell `source` over cells that are neither walls nor mines."""
    ncol = len(desc[0])
    start = divmod("".join(desc).index(source), ncol)
    dist, todo = {start: 0}, deque([start])
    while todo:
        r, c = todo.popleft()
        for dr, dc in MOVES:
            cell = (r + dr, c + dc)
            inside = 0 <= cell[0] < len(desc) and 0 <= cell[1] < ncol
            if inside and cell not in dist and desc[cell[0]][cell[1]] not in "#M":
                dist[cell] = dist[r, c] + 1
                todo.append(cell)
    return dist


def test_a_generated_map_has_between_one_and_1_plus_cells_over_16_mines() -> None:
    """Catches the default mine count drawing 0 (a map with nothing to avoid), against its docstring."""
    counts = ["".join(envs.random_map(8, seed)).count("M") for seed in range(100)]
    assert min(counts) >= 1 and max(counts) <= 1 + 64 // 16
    assert len(set(counts)) >= 4  # the count is drawn, not fixed


def test_generated_powers_sit_near_a_shortest_route() -> None:
    """Catches powers placed anywhere free instead of near the route (70 %), where a detour can pay.

    Over 100 10x10 maps 86 % of the powers are within 2 steps of a shortest safe route (55 % when placed
    uniformly)."""
    near = total = 0
    for seed in range(100):
        desc = envs.random_map(10, seed)
        from_start, from_goal = _steps_from(desc, "S"), _steps_from(desc, "G")
        length = from_start[divmod("".join(desc).index("G"), 10)]
        route = [cell for cell, d in from_start.items() if d + from_goal.get(cell, 10**6) == length]
        for i, ch in enumerate("".join(desc)):
            if ch == "P":
                r, c = divmod(i, 10)
                total += 1
                near += min(abs(r - a) + abs(c - b) for a, b in route) <= 2
    assert total > 100 and near / total > 0.75


def test_greedy_ties_are_broken_at_random() -> None:
    """Catches argmax ties going to the first action: a zero-initialised table would favour "up"."""
    env = gym.make("RobotMaze-v0", desc=["S..", "...", "..G"])
    agent = Sarsa(env, seed=906, epsilon_start=0.0, epsilon_end=0.0)
    picks = agent.predict(np.zeros(400, np.int64), deterministic=False).tolist()
    assert all(80 < picks.count(a) < 120 for a in (UP, RIGHT, DOWN, LEFT))
    firsts = {  # the behaviour too: the first step of a tie-only table is not always "up"
        int(Sarsa(env, seed=s, epsilon_start=0.0, epsilon_end=0.0).learn(1).visits[0].argmax())
        for s in range(907, 927)
    }
    assert len(firsts) > 1

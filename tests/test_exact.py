"""The exact check of a run (experiment/exact.py): the greedy policy against value iteration's optimum."""

from __future__ import annotations

import gymnasium as gym
import pytest

from agents import QLearning
from experiment.exact import exact_check, exact_line


def test_a_worked_example_on_a_two_cell_maze() -> None:
    env = gym.make("RobotMaze-v0", desc=["SG"])  # right reaches the goal (+100, the end); the rest hit walls
    agent = QLearning(env, seed=0)
    agent.q_table[0] = [0.0, 1.0, 0.0, 0.0]  # greedy: right
    check = exact_check(agent, env)
    expected = {"gamma": 0.99, "optimal_value": 100.0, "greedy_value": 100.0, "gap": 0.0, "optimal": True}
    assert check == expected
    assert exact_line(check).endswith("the greedy policy is optimal, worth 100.00 from the start")

    agent.q_table[0] = [1.0, 0.0, 0.0, 0.0]  # greedy: up, into the wall, -1 a step for ever: -1 / (1 - 0.99)
    check = exact_check(agent, env)
    assert check["greedy_value"] == pytest.approx(-100.0) and check["gap"] == pytest.approx(200.0)
    assert not check["optimal"]
    assert "is worth -100.00 from the start, 200 below the optimum's 100.00" in exact_line(check)


def test_the_agents_own_gamma_and_a_slipping_maze() -> None:
    env = gym.make("RobotMaze-v0", desc=["SG"], slip=0.2)  # a slip moves sideways: into a wall here
    agent = QLearning(env, seed=0, gamma=0.5)
    agent.q_table[0] = [0.0, 1.0, 0.0, 0.0]
    check = exact_check(agent, env)
    # V = 0.8 * 100 + 0.2 * (-1 + 0.5 V)  =>  V = 79.8 / 0.9
    assert check["gamma"] == 0.5 and check["greedy_value"] == pytest.approx(79.8 / 0.9) and check["optimal"]


def test_no_check_without_a_model_or_with_gamma_one() -> None:
    maze = gym.make("RobotMaze-v0")
    assert exact_check(QLearning(maze, seed=0, gamma=1.0), maze) is None  # a looping policy has no value
    cartpole = gym.make("CartPole-v1")
    assert exact_check(QLearning(maze, seed=0), cartpole) is None  # no P table, no Discrete observations


def test_a_table_too_large_to_check_quickly_is_not_checked() -> None:
    env = gym.make("RobotMaze-v0", desc=["S" + "P" * 10 + "G", "." * 12])  # 24 cells x 2**10 power masks
    assert env.observation_space.n == 24_576 and exact_check(QLearning(env, seed=0), env) is None


def test_states_asked_in_chunks_give_the_policy_asked_at_once() -> None:
    import numpy as np

    import envs

    env = gym.make("RobotMaze-v0", desc=["S" + "P" * 7 + "G"])  # 9 cells x 2**7 masks: 1,152 states
    agent = QLearning(env, seed=0).learn(3000)
    greedy = agent.predict(np.arange(env.observation_space.n), deterministic=True)
    value = envs.policy_evaluation(env, greedy, gamma=0.99)[env.unwrapped.start_state]
    assert exact_check(agent, env)["greedy_value"] == pytest.approx(value, abs=1e-9)


class Corridor(gym.Env):
    """A user's env in FrozenLake's convention, `P` and no `initial_state_distrib`: cells 0-4, a reset puts
    the walker on cell 2 (or, with `random_start`, on 1 or 3); cell 0 ends it at -1, cell 4 at +1."""

    observation_space = gym.spaces.Discrete(5)
    action_space = gym.spaces.Discrete(2)  # 0 left, 1 right

    def __init__(self, random_start: bool = False) -> None:
        self.random_start = random_start
        ends = {0: -1.0, 4: 1.0}
        self.P = {
            s: {
                a: [(1.0, s, 0.0, True)]
                if s in ends
                else [(1.0, s + 2 * a - 1, ends.get(s + 2 * a - 1, 0.0), s + 2 * a - 1 in ends)]
                for a in (0, 1)
            }
            for s in range(5)
        }

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.s = int(self.np_random.choice([1, 3])) if self.random_start else 2
        return self.s, {}

    def step(self, action):
        _, self.s, reward, terminated = self.P[self.s][int(action)][0]
        return self.s, reward, terminated, False, {}


def test_a_users_env_without_a_start_distribution_is_checked_from_the_state_its_resets_give() -> None:
    # The check took state 0 for the start: here a cell that ends the episode, "worth 0.00 from the start".
    env = Corridor()
    agent = QLearning(env, seed=0)
    agent.q_table[:] = [0.0, 1.0]  # greedy: right, two steps to +1
    check = exact_check(agent, env)
    assert check["optimal_value"] == pytest.approx(0.99) and check["optimal"]
    agent.q_table[1:3] = [1.0, 0.0]  # left from the start: -1 two steps on
    assert exact_check(agent, env)["greedy_value"] == pytest.approx(-0.99)
    assert exact_check(agent, Corridor(random_start=True)) is None  # a start of its own choosing: unknown

"""RobotMaze-v0's exact solver: value iteration (`envs.solve`) and policy evaluation against hand-worked
values and against the env's own step()."""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

from envs import RobotMazeEnv, policy_evaluation, solve

UP, RIGHT, DOWN, LEFT = 0, 1, 2, 3


def greedy_rollout(env: RobotMazeEnv, policy: np.ndarray, gamma: float) -> tuple[float, float, int]:
    """(undiscounted return, discounted return, steps) of the greedy policy, run through step()."""
    s, _ = env.reset(seed=0)
    total, discounted = 0.0, 0.0
    for t in range(100):
        s, r, terminated, truncated, _ = env.step(int(policy[s]))
        total += r
        discounted += gamma**t * r
        if terminated or truncated:
            return total, discounted, t + 1
    raise AssertionError("greedy policy did not finish within 100 steps")


def test_solve_takes_a_power_detour_when_it_pays() -> None:
    # S . G     Direct: R, R -> -1 + 0.99*100 = 98.0.
    # P P .     Detour: D, R (two powers), then R, U or U, R: +1 + 0.99*1 - 0.99**2 + 0.99**3*100
    #                   = 1 + 0.99 - 0.9801 + 97.0299 = 98.0398; undiscounted 1 + 1 - 1 + 100 = 101.
    env = RobotMazeEnv(["S.G", "PP."])
    v, q, policy = solve(env, gamma=0.99)
    assert v.dtype == q.dtype == np.float64 and policy.dtype == np.int64
    assert v.shape == (env.observation_space.n,) and q.shape == (env.observation_space.n, 4)
    assert q[env.start_state, RIGHT] == pytest.approx(98.0, abs=1e-8)
    assert v[env.start_state] == pytest.approx(98.0398, abs=1e-8)
    assert policy[env.start_state] == DOWN
    total, discounted, steps = greedy_rollout(env, policy, 0.99)
    assert (total, steps) == (101.0, 4) and discounted == pytest.approx(98.0398, abs=1e-8)


def test_policy_evaluation_in_slippery_corridor() -> None:
    # 1x4 corridor S..G with slip 0.5: a sideways slip goes off the grid and leaves the robot in place,
    # so each of the 3 cells takes a geometric number of steps with mean 1/0.5 = 2: 6 steps expected,
    # all -1 but the last (+100). Undiscounted: 100 - (6 - 1) = 95.
    # Discounted (gamma 0.9) one cell from G: V1 = 0.5*100 + 0.5*(-1 + 0.9*V1) -> V1 = 49.5/0.55 = 90.
    env = RobotMazeEnv(["S..G"], slip=0.5)
    _, _, policy = solve(env, gamma=0.99)
    assert policy[env.start_state] == RIGHT
    assert policy_evaluation(env, policy, gamma=1.0)[env.start_state] == pytest.approx(95.0, abs=1e-8)
    assert policy_evaluation(env, policy, gamma=0.9)[env.encode(0, 2, 0)] == pytest.approx(90.0, abs=1e-8)
    # The same through sampled episodes.
    env.reset(seed=1)
    returns = []
    for _ in range(2000):
        s, _ = env.reset()
        total, done = 0.0, False
        while not done:
            s, r, done, _, _ = env.step(int(policy[s]))
            total += r
        returns.append(total)
    assert np.mean(returns) == pytest.approx(95.0, abs=0.4)


def test_default_map_optimum_collects_the_powers() -> None:
    # Optimal at slip 0: top row, right column, a two-step jog: 14 steps over all three powers:
    # 10 * (-1) + 3 * (+1) + 100 = 93, against 11 * (-1) + 100 = 89 for the 12-step route past the mines.
    env = RobotMazeEnv()
    _, _, policy = solve(env, gamma=0.99)
    total, _, steps = greedy_rollout(env, policy, 0.99)
    assert (total, steps) == (93.0, 14)
    s = env.reset(seed=0)[0]
    for _ in range(steps):
        s = env.step(int(policy[s]))[0]
    assert env.decode(s)[2] == 0  # every power collected
    slippery = RobotMazeEnv(slip=0.2)
    _, _, pi = solve(slippery, gamma=0.99)
    assert 80.0 < policy_evaluation(slippery, pi, gamma=1.0)[slippery.start_state] < 93.0


def test_solve_works_on_frozenlake() -> None:
    # Non-slippery 4x4: the goal is 6 steps away and pays 1 on arrival: V(start) = 0.9**5.
    v, _, _ = solve(gym.make("FrozenLake-v1", is_slippery=False), gamma=0.9)
    assert v[0] == pytest.approx(0.9**5, abs=1e-9)


def test_terminated_outcomes_do_not_bootstrap() -> None:
    # State 1 loops on itself with reward 1: V1 = 1 / (1 - 0.9) = 10. State 0 pays 1 and terminates
    # "into" state 1, which must not add 0.9 * V1: V0 = 1.
    table = {0: {0: [(1.0, 1, 1.0, True)]}, 1: {0: [(1.0, 1, 1.0, False)]}}
    fake = SimpleNamespace(
        P=table, observation_space=gym.spaces.Discrete(2), action_space=gym.spaces.Discrete(1)
    )
    v, _, policy = solve(fake, gamma=0.9)
    np.testing.assert_allclose(v, [1.0, 10.0], atol=1e-8)
    np.testing.assert_allclose(policy_evaluation(fake, policy, gamma=0.9), [1.0, 10.0], atol=1e-8)


def test_policy_evaluation_accepts_action_probabilities() -> None:
    env = RobotMazeEnv(["S..G"], slip=0.5)
    _, _, policy = solve(env)
    one_hot = np.eye(4)[policy]
    np.testing.assert_allclose(policy_evaluation(env, one_hot), policy_evaluation(env, policy))
    with pytest.raises(ValueError, match="shape"):
        policy_evaluation(env, policy[:3])

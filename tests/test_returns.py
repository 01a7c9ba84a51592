"""TD errors, GAE and n-step targets as pure functions: by hand, against each other, and in a graph."""

import numpy as np
import pytest
import tensorflow as tf

from agents.deep.returns import gae_advantages, n_step_targets, td_errors


def random_rollout(seed: int, n_steps: int = 7, n_envs: int = 3):
    rng = np.random.default_rng(seed)
    rewards = rng.normal(size=(n_steps, n_envs))
    values = rng.normal(size=(n_steps, n_envs))
    next_values = rng.normal(size=(n_steps, n_envs))
    ended = rng.random((n_steps, n_envs)) < 0.3
    terminated = (ended & (rng.random((n_steps, n_envs)) < 0.5)).astype(float)
    done = ended.astype(float)
    # Within an episode s'_t is s_{t+1}: the same state has the same value.
    next_values[:-1] = np.where(ended[:-1], next_values[:-1], values[1:])
    return rewards, values, next_values, terminated, done


def test_td_error_drops_the_next_value_only_on_termination():
    delta = td_errors(
        np.array([1.0, 1.0]), np.array([0.5, 0.5]), np.array([2.0, 2.0]), np.array([0.0, 1.0]), 0.9
    )
    np.testing.assert_allclose(delta, [1.0 + 0.9 * 2.0 - 0.5, 1.0 - 0.5])


def test_n_step_targets_by_hand():
    # One env, four steps: the episode is truncated after step 1 (bootstrap from its own final state,
    # V = 10) and a new one terminates at step 3; the rollout ends there.
    rewards = np.array([[1.0], [2.0], [3.0], [4.0]])
    next_values = np.array([[5.0], [10.0], [6.0], [7.0]])
    terminated = np.array([[0.0], [0.0], [0.0], [1.0]])
    done = np.array([[0.0], [1.0], [0.0], [1.0]])
    g = 0.5
    targets = n_step_targets(rewards, np.zeros_like(rewards), next_values, terminated, done, g)
    step1 = 2.0 + g * 10.0
    step3 = 4.0
    expected = [1.0 + g * step1, step1, 3.0 + g * step3, step3]
    np.testing.assert_allclose(targets[:, 0], expected)


def test_rollout_end_bootstraps_from_the_last_next_value():
    targets = n_step_targets(
        np.array([[1.0], [1.0]]),
        np.zeros((2, 1)),
        np.array([[0.0], [8.0]]),
        np.zeros((2, 1)),
        np.zeros((2, 1)),
        0.5,
    )
    np.testing.assert_allclose(targets[:, 0], [1.0 + 0.5 * (1.0 + 0.5 * 8.0), 1.0 + 0.5 * 8.0])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gae_with_lambda_one_is_the_n_step_return_minus_the_value(seed):
    rewards, values, next_values, terminated, done = random_rollout(seed)
    advantages = gae_advantages(rewards, values, next_values, terminated, done, 0.97, 1.0)
    targets = n_step_targets(rewards, values, next_values, terminated, done, 0.97)
    np.testing.assert_allclose(advantages + values, targets, rtol=1e-12, atol=1e-12)


def test_gae_with_lambda_zero_is_the_one_step_td_error():
    rewards, values, next_values, terminated, done = random_rollout(3)
    advantages = gae_advantages(rewards, values, next_values, terminated, done, 0.9, 0.0)
    np.testing.assert_allclose(advantages, td_errors(rewards, values, next_values, terminated, 0.9))


def test_gae_recursion_by_hand():
    rewards = np.array([[1.0], [0.0]])
    values = np.array([[0.5], [0.2]])
    next_values = np.array([[0.2], [0.4]])
    zeros = np.zeros((2, 1))
    g, lam = 0.9, 0.5
    d0, d1 = 1.0 + g * 0.2 - 0.5, 0.0 + g * 0.4 - 0.2
    advantages = gae_advantages(rewards, values, next_values, zeros, zeros, g, lam)
    np.testing.assert_allclose(advantages[:, 0], [d0 + g * lam * d1, d1])


def test_the_same_functions_run_in_a_traced_graph():
    rollout = random_rollout(4)

    @tf.function
    def graph(*arrays):
        return gae_advantages(*arrays, 0.95, 0.8, stack=tf.stack, unstack=tf.unstack)

    expected = gae_advantages(*rollout, 0.95, 0.8)
    tensors = [tf.constant(x, tf.float32) for x in rollout]
    np.testing.assert_allclose(graph(*tensors).numpy(), expected, rtol=1e-5, atol=1e-5)

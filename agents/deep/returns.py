"""TD targets and advantages of a rollout, as pure functions of arrays shaped (n_steps, n_envs).

Every transition carries its own next value, V(s') of the observation the env really returned after it
(the final observation when an episode ended), so a rollout never pairs the last state of one episode
with the first state of the next. The chain of a return is cut wherever an episode ended (`done`), and
V(s') is dropped only on termination: a truncated episode still bootstraps from its true final state.

The arithmetic works alike on numpy arrays and TensorFlow tensors; pass `stack=tf.stack` (and to
`gae_advantages` `unstack=tf.unstack`) inside a graph.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np


def td_errors(rewards: Any, values: Any, next_values: Any, terminated: Any, gamma: float) -> Any:
    """delta_t = r_t + gamma V(s'_t) - V(s_t), with V(s'_t) = 0 when the step terminated the episode."""
    return rewards + gamma * (1.0 - terminated) * next_values - values


def gae_advantages(
    rewards: Any,
    values: Any,
    next_values: Any,
    terminated: Any,
    done: Any,
    gamma: float,
    lam: float,
    stack: Callable[[list[Any]], Any] = np.stack,
    unstack: Callable[[Any], list[Any]] = list,
) -> Any:
    """Generalised advantage estimates A_t = delta_t + gamma lam (1 - done_t) A_{t+1} (Schulman et al. 2016).

    lam = 0 gives the one-step TD error; lam = 1 gives the n-step return minus V(s_t), bootstrapped from
    V(s') at the end of the rollout and at truncations. `done` is terminated or truncated. In a graph pass
    `unstack=tf.unstack` too: one op for all rows, where indexing row by row traces a slice each.
    """
    deltas = unstack(td_errors(rewards, values, next_values, terminated, gamma))
    not_done = unstack(1.0 - done)
    n_steps = len(deltas)
    advantages: list[Any] = [None] * n_steps
    running = 0.0 * deltas[-1]
    for t in reversed(range(n_steps)):
        running = deltas[t] + gamma * lam * not_done[t] * running
        advantages[t] = running
    return stack(advantages)


def n_step_targets(
    rewards: Any,
    values: Any,
    next_values: Any,
    terminated: Any,
    done: Any,
    gamma: float,
    stack: Callable[[list[Any]], Any] = np.stack,
) -> Any:
    """The critic's n-step TD targets G_t = r_t + gamma G_{t+1} ..., bootstrapped from V(s') at the cut.

    Written out directly (not through GAE) so the tests can check one against the other.
    """
    n_steps = len(rewards) if isinstance(rewards, np.ndarray) else int(rewards.shape[0])
    targets: list[Any] = [None] * n_steps
    following = next_values[-1]
    for t in reversed(range(n_steps)):
        # After the last step, or where the episode ended, the tail is V(s'_t); otherwise it is G_{t+1}.
        tail = next_values[t] if t == n_steps - 1 else done[t] * next_values[t] + (1.0 - done[t]) * following
        following = rewards[t] + gamma * (1.0 - terminated[t]) * tail
        targets[t] = following
    return stack(targets)

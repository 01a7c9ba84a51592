"""DQN's bootstrap targets as pure functions, so the update step and the tests share one definition.

    DQN (Mnih et al. 2015):        y = r + gamma (1 - terminated) max_a' Q_target(s', a')
    Double DQN (van Hasselt 2016): y = r + gamma (1 - terminated) Q_target(s', argmax_a' Q_online(s', a'))

Only termination stops the bootstrap: a transition cut by a time limit (truncated) still bootstraps from s'.
"""

from __future__ import annotations

import tensorflow as tf


def dqn_targets(
    rewards: tf.Tensor,
    terminated: tf.Tensor,
    next_q_target: tf.Tensor,
    next_q_online: tf.Tensor | None = None,
    *,
    gamma: float,
) -> tf.Tensor:
    """TD targets of a batch: rewards (B,), terminated (B,) 0/1, next_q_* (B, n_actions).

    With `next_q_online` (Double DQN) the online network picks the next action and the target network
    values it, which removes the max operator's upward bias; without it the target network does both.
    """
    rewards = tf.convert_to_tensor(rewards, tf.float32)
    terminated = tf.cast(terminated, tf.float32)
    next_q_target = tf.convert_to_tensor(next_q_target, tf.float32)
    if next_q_online is None:
        next_value = tf.reduce_max(next_q_target, axis=1)
    else:
        next_actions = tf.argmax(next_q_online, axis=1, output_type=tf.int32)
        next_value = tf.gather(next_q_target, next_actions, axis=1, batch_dims=1)
    return rewards + gamma * (1.0 - terminated) * next_value

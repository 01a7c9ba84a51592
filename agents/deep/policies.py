"""The actor's policy heads: softmax over logits, and a Gaussian with a learned log std.

Log-probabilities and entropies run inside the update's graph; sampling runs in numpy on the output of
the actor's numpy twin (agents.numpy_forward), with the agent's own generator.
"""

from __future__ import annotations

import math

import numpy as np
import tensorflow as tf

LOG_2PI = math.log(2.0 * math.pi)

# ---- policy math inside the graph -----------------------------------------------------------------------


def categorical_log_prob(logits: tf.Tensor, actions: tf.Tensor) -> tf.Tensor:
    """log pi(a|s) of a softmax (Gibbs) policy."""
    log_probs = tf.nn.log_softmax(logits)
    return tf.gather(log_probs, actions, batch_dims=1)


def categorical_entropy(logits: tf.Tensor) -> tf.Tensor:
    log_probs = tf.nn.log_softmax(logits)
    return -tf.reduce_sum(tf.exp(log_probs) * log_probs, axis=-1)


def gaussian_log_prob(mean: tf.Tensor, log_std: tf.Tensor, actions: tf.Tensor) -> tf.Tensor:
    """log pi(a|s) of a diagonal Gaussian, for the unclipped sample the agent drew."""
    z = (actions - mean) * tf.exp(-log_std)
    return (
        -0.5 * tf.reduce_sum(tf.square(z), axis=-1) - tf.reduce_sum(log_std) - 0.5 * LOG_2PI * mean.shape[-1]
    )


def gaussian_entropy(log_std: tf.Tensor) -> tf.Tensor:
    """State-independent: the entropy of N(mu, sigma^2) does not depend on mu."""
    return tf.reduce_sum(log_std) + 0.5 * (1.0 + LOG_2PI) * log_std.shape[-1]


# ---- acting in numpy --------------------------------------------------------------------------------------


def sample_categorical(logits: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One draw per row by the Gumbel-max trick: argmax(logits + Gumbel noise) ~ softmax(logits)."""
    return np.argmax(logits + rng.gumbel(size=logits.shape), axis=-1)


def sample_gaussian(mean: np.ndarray, log_std: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return mean + np.exp(log_std) * rng.standard_normal(mean.shape).astype(mean.dtype)

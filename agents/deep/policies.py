"""The actor's policy heads: softmax over logits, and a Gaussian with a learned log std.

Log-probabilities and entropies run inside the update's graph; sampling runs in numpy on the output of
the actor's numpy twin (agents/deep/fast_forward.py), with the agent's own generator.
"""

from __future__ import annotations

import math

import numpy as np
import tensorflow as tf

from agents.deep.networks import select

LOG_2PI = math.log(2.0 * math.pi)

# ---- policy math inside the graph -----------------------------------------------------------------------


def categorical_log_prob(logits: tf.Tensor, actions: tf.Tensor) -> tf.Tensor:
    """log pi(a|s) of a softmax (Gibbs) policy."""
    return select(tf.nn.log_softmax(logits), actions)


def categorical_entropy(logits: tf.Tensor) -> tf.Tensor:
    log_probs = tf.nn.log_softmax(logits)
    return -tf.reduce_sum(tf.exp(log_probs) * log_probs, axis=-1)


def gaussian_log_prob(mean: tf.Tensor, log_std: tf.Tensor, actions: tf.Tensor) -> tf.Tensor:
    """log pi(a|s) of a diagonal Gaussian, for the unclipped sample the agent drew; `log_std` is one row
    for every state (shape (action dims,)) or one row per state (gSDE)."""
    z = (actions - mean) * tf.exp(-log_std)
    return (
        -0.5 * tf.reduce_sum(tf.square(z), axis=-1)
        - tf.reduce_sum(log_std, axis=-1)
        - 0.5 * LOG_2PI * mean.shape[-1]
    )


def gaussian_entropy(log_std: tf.Tensor) -> tf.Tensor:
    """The entropy of N(mu, sigma^2) does not depend on mu: one value per row of `log_std`."""
    return tf.reduce_sum(log_std, axis=-1) + 0.5 * (1.0 + LOG_2PI) * log_std.shape[-1]


def gsde_log_std(features: tf.Tensor, log_std: tf.Tensor) -> tf.Tensor:
    """log sigma(s) of gSDE's noise theta^T f(s), theta_ij ~ N(0, exp(log_std_ij)^2): action j's variance is
    sum_i f_i(s)^2 exp(log_std_ij)^2, plus 1e-6 as in SB3's StateDependentNoiseDistribution."""
    variance = tf.matmul(tf.square(features), tf.exp(2.0 * log_std))
    return 0.5 * tf.math.log(variance + 1e-6)


# ---- acting in numpy --------------------------------------------------------------------------------------


def sample_categorical(logits: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One draw per row by the Gumbel-max trick: argmax(logits + Gumbel noise) ~ softmax(logits)."""
    return np.argmax(logits + rng.gumbel(size=logits.shape), axis=-1)


def sample_gaussian(mean: np.ndarray, log_std: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return mean + np.exp(log_std) * rng.standard_normal(mean.shape).astype(mean.dtype)


def sample_gsde_matrices(log_std: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """n exploration matrices theta (features x action dims), entries N(0, exp(log_std)^2): one per env."""
    return np.exp(log_std) * rng.standard_normal((n, *log_std.shape)).astype(np.float32)


def gsde_noise(features: np.ndarray, matrices: np.ndarray) -> np.ndarray:
    """theta_b^T f(s_b) for every row b: the noise added to the mean, linear in the features."""
    return np.einsum("bi,bij->bj", features, matrices)

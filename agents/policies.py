"""The actor's policy heads (softmax over logits, Gaussian with a learned log std) and a numpy forward pass.

Acting happens once per env step for a whole batch of envs; calling a Keras model (or even a tf.function)
for a (8, 4) batch costs far more than the arithmetic, so the actor is replayed in numpy from a copy of its
weights, refreshed after every update. The numpy pass covers the chains of built-in layers our networks
use; any other architecture (a subclass's own `build_actor`) falls back to a traced TensorFlow call.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import keras
import numpy as np
import tensorflow as tf

LOG_2PI = math.log(2.0 * math.pi)

_ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "linear": lambda x: x,
    "tanh": np.tanh,
    "relu": lambda x: np.maximum(x, 0.0),
    "sigmoid": lambda x: 1.0 / (1.0 + np.exp(-x)),
    "elu": lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, 0.0))),
    "softplus": lambda x: np.logaddexp(x, 0.0),
    "silu": lambda x: x / (1.0 + np.exp(-x)),
}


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


class NumpyForward:
    """A Keras model replayed in numpy: the same outputs, without TensorFlow's per-call overhead.

    `ops` is None when the model is not a plain chain of the layers below; `__call__` then runs the model
    through one traced tf.function instead (fixed input signature, so it is traced once).
    """

    def __init__(self, model: keras.Model) -> None:
        self.model = model
        self.weights = list(model.weights)
        self.shapes = [tuple(w.shape) for w in self.weights]
        self.sizes = [math.prod(s) for s in self.shapes]
        self.arrays: list[np.ndarray] = [np.asarray(w.numpy()) for w in self.weights]
        self.ops = self._chain(model)
        if self.ops is None:
            spec = model.inputs[0]
            signature = [tf.TensorSpec((None, *spec.shape[1:]), spec.dtype)]
            self._traced = tf.function(lambda x: model(x, training=False), input_signature=signature)

    def _chain(self, model: keras.Model) -> list[tuple[str, keras.layers.Layer]] | None:
        layers = model.layers
        if len(model.inputs) != 1 or len(model.outputs) != 1 or model.outputs[0] is not layers[-1].output:
            return None
        ops = []
        for prev, layer in itertools.pairwise(layers):
            if layer.input is not prev.output:
                return None
            if isinstance(layer, keras.layers.Dense):
                if layer.activation.__name__ not in _ACTIVATIONS:
                    return None
                ops.append(("dense", layer))
            elif isinstance(layer, keras.layers.CategoryEncoding) and layer.output_mode == "one_hot":
                ops.append(("one_hot", layer))
            elif isinstance(layer, keras.layers.Rescaling):
                ops.append(("rescale", layer))
            elif isinstance(layer, keras.layers.Flatten):
                ops.append(("flatten", layer))
            elif isinstance(layer, keras.layers.BatchNormalization) and not (layer.center or layer.scale):
                ops.append(("normalize", layer))
            else:
                return None
        self._index = {id(w): i for i, w in enumerate(self.weights)}
        return ops

    def set_flat(self, flat: np.ndarray) -> None:
        """Install weights from one flat vector laid out as `model.weights` (views, no copies)."""
        arrays, start = [], 0
        for shape, size in zip(self.shapes, self.sizes, strict=True):
            arrays.append(flat[start : start + size].reshape(shape))
            start += size
        self.arrays = arrays

    def _w(self, variable: keras.Variable) -> np.ndarray:
        return self.arrays[self._index[id(variable)]]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if self.ops is None:
            return self._traced(x).numpy()
        for kind, layer in self.ops:
            if kind == "dense":
                x = x @ self._w(layer.kernel)
                if layer.use_bias:
                    x = x + self._w(layer.bias)
                x = _ACTIVATIONS[layer.activation.__name__](x)
            elif kind == "one_hot":
                x = np.eye(layer.num_tokens, dtype=np.float32)[x.astype(np.int64)]
            elif kind == "rescale":
                x = x.astype(np.float32) * np.float32(layer.scale) + np.float32(layer.offset)
            elif kind == "flatten":
                x = x.reshape(len(x), -1)
            else:
                mean, var = self._w(layer.moving_mean), self._w(layer.moving_variance)
                x = (x - mean) / np.sqrt(var + layer.epsilon)
        return x

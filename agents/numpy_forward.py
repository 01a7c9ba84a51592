"""A small Keras model replayed in numpy: the same outputs without TensorFlow's per-call overhead.

Acting happens once per env step; calling a Keras model (or even a tf.function) on a (8, 4) batch costs
far more than the arithmetic, so the actor (ActorCritic) and the Q-network (DQN) act through a numpy copy
of their weights, refreshed after every update. The copy covers the chains of built-in layers our networks
use; any other architecture (a subclass's own network) falls back to one traced TensorFlow call.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import keras
import numpy as np
import tensorflow as tf

_ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "linear": lambda x: x,
    "tanh": np.tanh,
    "relu": lambda x: np.maximum(x, 0.0),
    "sigmoid": lambda x: 1.0 / (1.0 + np.exp(-x)),
    "elu": lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, 0.0))),
    "softplus": lambda x: np.logaddexp(x, 0.0),
    "silu": lambda x: x / (1.0 + np.exp(-x)),
}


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

    def _chain(self, model: keras.Model) -> list[tuple] | None:
        """The layers as ops with every weight resolved to its index in `arrays`, once.

        Resolving here keeps Keras' attribute lookups (a `kernel` property costs microseconds) out of
        `__call__`, which runs once per env step.
        """
        layers = model.layers
        if len(model.inputs) != 1 or len(model.outputs) != 1 or model.outputs[0] is not layers[-1].output:
            return None
        index = {id(w): i for i, w in enumerate(self.weights)}
        ops: list[tuple] = []
        for prev, layer in itertools.pairwise(layers):
            if layer.input is not prev.output:
                return None
            if isinstance(layer, keras.layers.Dense):
                act = _ACTIVATIONS.get(layer.activation.__name__)
                if act is None:
                    return None
                bias = index[id(layer.bias)] if layer.use_bias else None
                ops.append(("dense", index[id(layer.kernel)], bias, act))
            elif isinstance(layer, keras.layers.CategoryEncoding) and layer.output_mode == "one_hot":
                ops.append(("one_hot", np.eye(layer.num_tokens, dtype=np.float32)))
            elif isinstance(layer, keras.layers.Rescaling):
                ops.append(("rescale", np.float32(layer.scale), np.float32(layer.offset)))
            elif isinstance(layer, keras.layers.Flatten):
                ops.append(("flatten",))
            elif isinstance(layer, keras.layers.BatchNormalization) and not (layer.center or layer.scale):
                ops.append(
                    (
                        "normalize",
                        index[id(layer.moving_mean)],
                        index[id(layer.moving_variance)],
                        layer.epsilon,
                    )
                )
            else:
                return None
        return ops

    def refresh(self) -> None:
        """Copy the model's current weights (after an update made outside `set_flat`)."""
        self.arrays = [np.asarray(w.numpy()) for w in self.weights]

    @property
    def in_numpy(self) -> bool:
        """False when the model is not a plain chain and calls go through TensorFlow instead."""
        return self.ops is not None

    def set_flat(self, flat: np.ndarray) -> None:
        """Install weights from one flat vector laid out as `model.weights` (views, no copies)."""
        arrays, start = [], 0
        for shape, size in zip(self.shapes, self.sizes, strict=True):
            arrays.append(flat[start : start + size].reshape(shape))
            start += size
        self.arrays = arrays

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if self.ops is None:
            return self._traced(x).numpy()
        w = self.arrays
        for op in self.ops:
            kind = op[0]
            if kind == "dense":
                _, kernel, bias, act = op
                x = x @ w[kernel] if bias is None else x @ w[kernel] + w[bias]
                x = act(x)
            elif kind == "one_hot":
                x = op[1][x.astype(np.int64)]
            elif kind == "rescale":
                x = x.astype(np.float32) * op[1] + op[2]
            elif kind == "flatten":
                x = x.reshape(len(x), -1)
            else:
                _, mean, var, eps = op
                x = (x - w[mean]) / np.sqrt(w[var] + eps)
        return x

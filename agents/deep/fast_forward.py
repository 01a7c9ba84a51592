"""Acting through a Keras model at the speed of numpy, for exactly the models numpy provably reproduces.

An agent acts once per env step, on a batch of one to a few observations. For our small MLPs the
arithmetic is microseconds; a Keras call costs about 1 ms and a traced tf.function about 0.2 ms. So a model
that is a plain chain of the layers below is replayed in numpy from a copy of its weights, refreshed after
every update: with it ActorCritic trains CartPole at about 24k env steps/s (8 envs), against about 9k
through the traced call (bench/vs_sb3.py --only throughput).

"Provably": the chain is read off the model's own graph (any branch, nested model, unknown layer or layer
option refuses it), and its output is then checked against `model(x)` on a probe batch to 1e-5. Every
other model (two heads, skip connections, custom layers, ...) runs through one traced call of the model
itself, with `training=False`, so Dropout is off and normalisation layers use their statistics.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import keras
import numpy as np
import tensorflow as tf

Op = Callable[[np.ndarray, list[np.ndarray]], np.ndarray]

_ACTIVATIONS: dict[Callable, Callable[[np.ndarray], np.ndarray]] = {
    keras.activations.linear: lambda x: x,
    keras.activations.tanh: np.tanh,
    keras.activations.relu: lambda x: np.maximum(x, 0.0),
    keras.activations.sigmoid: lambda x: 1.0 / (1.0 + np.exp(-x)),
    keras.activations.elu: lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, 0.0))),
    keras.activations.softplus: lambda x: np.logaddexp(x, 0.0),
    keras.activations.silu: lambda x: x / (1.0 + np.exp(-x)),
    keras.activations.hard_tanh: lambda x: np.clip(x, -1.0, 1.0),
}
"""Keras activation functions (compared by identity, so a callable object or layer is simply unknown)."""


class FastForward:
    """`model(x, training=False)` as numpy arrays, by the numpy chain when it provably matches, else Keras."""

    def __init__(
        self, model: keras.Model, observation_space: gym.Space, trained_by: keras.Model | None = None
    ) -> None:
        """`trained_by`: a model of the same weights whose fit() also makes this copy stale (gSDE's features
        model is the actor's layers: a Keras user fits the actor)."""
        self.model = model
        self.weights = list(model.weights)
        self.arrays: list[np.ndarray] = [np.asarray(w.numpy()) for w in self.weights]
        self.stale = False
        """True once a weight was assigned outside training (set_weights, load_weights): the copy is then
        read again before the next call, so `predict` follows the model as a Keras user changed it."""
        self.ops = _chain(model, {id(w): i for i, w in enumerate(self.weights)})
        if self.ops is not None and not self._matches(observation_space):
            self.ops = None
        if self.ops is not None:
            for owner, method in ((w, "assign") for w in self.weights):
                _watch(owner, method, self)
            for method in ("fit", "train_on_batch"):  # Keras' own training steps in graphs of its own
                for trainer in {id(m): m for m in (model, trained_by or model)}.values():
                    _watch(trainer, method, self)
        if self.ops is None:  # traced once, on the first call: the signature leaves the batch size open
            spec = model.inputs[0]
            signature = [tf.TensorSpec((None, *spec.shape[1:]), spec.dtype)]
            self._traced = tf.function(lambda x: model(x, training=False), input_signature=signature)
            self._concrete: Callable | None = None

    @property
    def in_numpy(self) -> bool:
        """True when calls run in numpy; False when they go through the traced Keras model."""
        return self.ops is not None

    def _matches(self, space: gym.Space) -> bool:
        if len(self.model.inputs) != 1 or len(self.model.outputs) != 1:
            return False
        probe = _probe(space)
        expected = np.asarray(self.model(probe, training=False))
        got = self(probe)
        return got.shape == expected.shape and bool(np.allclose(got, expected, rtol=1e-5, atol=1e-5))

    def refresh(self, arrays: list[np.ndarray] | None = None) -> None:
        """Take the model's weights after an update: as given (the update's outputs) or read from it."""
        self.arrays = (
            [np.asarray(w.numpy()) for w in self.weights]
            if arrays is None
            else [np.asarray(a) for a in arrays]
        )
        self.stale = False

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if self.ops is None:
            # Called as its concrete function, past tf.function's argument matching: 0.51 against 0.81 ms
            # of CPU a call for TD3's (400, 300) bfloat16 actor on one observation.
            if self._concrete is None:
                self._concrete = self._traced.get_concrete_function()
            return self._concrete(x).numpy()
        if self.stale:
            self.refresh()
        w = self.arrays
        for op in self.ops:
            x = op(x, w)
        return x


def _watch(owner: Any, method: str, copy: FastForward) -> None:
    """Mark `copy` stale after every call of `owner.method`: a weight's `assign` (Keras' set_weights,
    load_weights, assign_add and assign_sub all go through it), a model's `fit` or `train_on_batch`.

    Why: the numpy copy is refreshed after every update of the agent's, but a user's own set_weights or
    fit() would otherwise leave `predict`, and exploration, acting on the old weights. The agent's updates
    run in traced graphs, where an `assign` hook runs only while tracing, and refresh the copy themselves.
    """
    key = f"_fast_forward_{method}"
    copies = getattr(owner, key, None)
    if copies is None:
        copies, original = weakref.WeakSet(), getattr(owner, method)

        def watched(*args: Any, **kwargs: Any) -> Any:
            try:
                return original(*args, **kwargs)
            finally:
                for each in list(copies):
                    each.stale = True

        object.__setattr__(owner, method, watched)  # past keras.Model's attribute tracking
        object.__setattr__(owner, key, copies)
    copies.add(copy)


def _probe(space: gym.Space) -> np.ndarray:
    """Seven observations of `space` spread over its range, to check the numpy chain against Keras."""
    rng = np.random.default_rng(0)
    if isinstance(space, gym.spaces.Discrete):
        return (space.start + rng.integers(space.n, size=7)).astype(np.int64)
    low = np.clip(np.nan_to_num(space.low, neginf=-3.0), -10.0, 10.0)
    high = np.clip(np.nan_to_num(space.high, posinf=3.0), -10.0, 10.0)
    return rng.uniform(low, high, size=(7, *space.shape)).astype(np.float32)


def _chain(model: keras.Model, index: dict[int, int]) -> list[Op] | None:
    """The model's layers as numpy ops, or None if it is not a single chain of layers we know.

    A Sequential model is a chain by construction (its `.layers` has no InputLayer); a functional one is a
    chain when every layer takes the previous layer's output and the model's output is the last layer's.
    """
    layers = [layer for layer in model.layers if not isinstance(layer, keras.layers.InputLayer)]
    if not layers or any(
        keras.backend.standardize_dtype(layer.compute_dtype) != "float32" for layer in layers
    ):
        return None  # a float16 or bfloat16 layer is the model's arithmetic, not numpy's float32
    if not isinstance(model, keras.Sequential):
        try:
            tensors = [model.inputs[0], *(layer.output for layer in layers)]
            if any(layer.input is not prev for layer, prev in zip(layers, tensors, strict=False)):
                return None
            if model.outputs[0] is not tensors[-1]:
                return None
        except (AttributeError, ValueError):  # a layer used twice has no single .input / .output
            return None
    ops = [_op(layer, index) for layer in layers]
    return None if any(op is None for op in ops) else ops  # type: ignore[return-value]


def _op(layer: keras.layers.Layer, index: dict[int, int]) -> Op | None:
    """One layer as a numpy op on (x, weights); None when the layer or one of its options is not covered."""
    if isinstance(layer, keras.layers.Dense):
        act = _ACTIVATIONS.get(layer.activation)
        plain = (
            not getattr(layer, "lora_enabled", False) and getattr(layer, "quantization_mode", None) is None
        )
        k = index.get(id(layer.kernel))
        if act is None or not plain or k is None:
            return None
        if not layer.use_bias:
            return lambda x, w: act(x @ w[k])
        b = index[id(layer.bias)]
        return lambda x, w: act(x @ w[k] + w[b])
    if isinstance(layer, keras.layers.Activation):
        return _unary(_ACTIVATIONS.get(layer.activation))
    if isinstance(layer, keras.layers.ReLU):
        plain = layer.max_value is None and not layer.negative_slope and not layer.threshold
        return _unary(_ACTIVATIONS[keras.activations.relu] if plain else None)
    if isinstance(layer, keras.layers.Dropout):
        return lambda x, w: x  # inactive when acting
    if isinstance(layer, keras.layers.Flatten):
        return lambda x, w: x.reshape(len(x), -1)
    if isinstance(layer, keras.layers.CategoryEncoding) and layer.output_mode == "one_hot":
        eye = np.eye(layer.num_tokens, dtype=np.float32)
        return lambda x, w: eye[x.astype(np.int64)]
    if isinstance(layer, keras.layers.Rescaling):
        # a scalar or one value per feature (DDPG's and TD3's actors map tanh to each action's bounds)
        scale, offset = np.asarray(layer.scale, np.float32), np.asarray(layer.offset, np.float32)
        return lambda x, w: x.astype(np.float32) * scale + offset
    if isinstance(layer, (keras.layers.BatchNormalization, keras.layers.LayerNormalization)):
        axis = layer.axis if isinstance(layer.axis, int) else tuple(layer.axis)
        last = (-1, (-1,), len(layer.input.shape) - 1, (len(layer.input.shape) - 1,))
        if axis not in last or getattr(layer, "rms_scaling", False):
            return None
        if isinstance(layer, keras.layers.BatchNormalization):
            return _normalize(layer, index, layer.moving_mean, layer.moving_variance)
        return _normalize(layer, index, None, None)
    return None


def _unary(act: Callable[[np.ndarray], np.ndarray] | None) -> Op | None:
    return None if act is None else (lambda x, w: act(x))


def _normalize(layer: keras.layers.Layer, index: dict[int, int], mean_var: object, var_var: object) -> Op:
    """(x - mean) / sqrt(var + eps) * gamma + beta: batch norm (moving statistics) or layer norm (per row)."""
    eps = np.float32(layer.epsilon)
    g = index[id(layer.gamma)] if layer.scale else None
    b = index[id(layer.beta)] if layer.center else None
    m = None if mean_var is None else index[id(mean_var)]
    v = None if var_var is None else index[id(var_var)]

    def op(x: np.ndarray, w: list[np.ndarray]) -> np.ndarray:
        if m is None:
            mean, var = x.mean(-1, keepdims=True), x.var(-1, keepdims=True)
        else:
            mean, var = w[m], w[v]
        x = (x - mean) / np.sqrt(var + eps)
        if g is not None:
            x = x * w[g]
        return x if b is None else x + w[b]

    return op

"""A DDPG/TD3 actor's file gives the bounded action itself, whatever the user's actor ends in.

The contract says `actor.keras` loads in plain Keras and gives the action within the bounds. The preset's
actor does by construction (tanh, then a Rescaling to the bounds); a user's `build_actor` need not, and
`predict` clips its output, as SB3 does. Such an actor is saved with a clip to the bounds after it, made of
built-in layers (safe mode loads it), and our own load takes the clip off again, so training resumes on the
network that was trained (a clip inside it would stop the gradient outside the bounds).
"""

from __future__ import annotations

from typing import Any

import keras
import numpy as np

CLIP_LAYERS = ("to_unit_box", "clip_unit_box", "from_unit_box")
"""The names of the three layers of the clip: to [0, 1] per action, ReLU(max 1), back to the bounds."""

_RANGES: dict[str, tuple[float, float]] = {
    "tanh": (-1.0, 1.0),
    "hard_tanh": (-1.0, 1.0),
    "softsign": (-1.0, 1.0),
    "sigmoid": (0.0, 1.0),
    "hard_sigmoid": (0.0, 1.0),
}
"""Keras activations by name and the interval they map every input into."""


def output_interval(model: keras.Model) -> tuple[np.ndarray, np.ndarray] | None:
    """(low, high) that the model's output provably stays within, read off its last layers: a bounded
    activation, then any Rescalings. None when no such bound can be read (a linear or ReLU output, say)."""
    tensor = model.outputs[0]
    scale, offset = np.float64(1.0), np.float64(0.0)  # output = scale * inner + offset
    while True:
        layer = getattr(getattr(tensor, "_keras_history", None), "operation", None)
        if isinstance(layer, keras.layers.Rescaling):
            s = np.asarray(layer.scale, np.float64)
            scale, offset = scale * s, offset + scale * np.asarray(layer.offset, np.float64)
            try:
                tensor = layer.input
            except (AttributeError, ValueError):  # a layer used twice has no single input
                return None
            continue
        activation = getattr(layer, "activation", None)
        name = getattr(activation, "__name__", None)
        if name not in _RANGES:
            return None
        a, b = (scale * v + offset for v in _RANGES[name])
        return np.minimum(a, b), np.maximum(a, b)


def is_bounded(model: keras.Model, low: np.ndarray, high: np.ndarray) -> bool:
    """Whether the model's output provably lies within [low, high] (to float32 rounding)."""
    interval = output_interval(model)
    if interval is None:
        return False
    slack = 1e-6 * np.maximum(1.0, np.abs(high - low))
    return bool(np.all(interval[0] >= low - slack) and np.all(interval[1] <= high + slack))


def with_clip(model: keras.Model, low: np.ndarray, high: np.ndarray) -> keras.Model:
    """The model, then its output clipped to [low, high] per action (the same layer objects, three more)."""
    width = (np.asarray(high, np.float64) - low).reshape(-1)
    unit = keras.layers.Rescaling((1.0 / width).tolist(), offset=(-low.reshape(-1) / width).tolist(),
                                  name=CLIP_LAYERS[0])(model.outputs[0])  # fmt: skip
    unit = keras.layers.ReLU(max_value=1.0, name=CLIP_LAYERS[1])(unit)
    out = keras.layers.Rescaling(width.tolist(), offset=low.reshape(-1).tolist(), name=CLIP_LAYERS[2])(unit)
    return keras.Model(model.inputs, out, name=model.name)


def without_clip(model: keras.Model) -> keras.Model:
    """A loaded actor without the clip `with_clip` added (as it was trained); any other model as it is."""
    names = [layer.name for layer in model.layers[-3:]]
    if names != list(CLIP_LAYERS):
        return model
    inner: Any = model.get_layer(CLIP_LAYERS[0]).input
    return keras.Model(model.inputs, inner, name=model.name)

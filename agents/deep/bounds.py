"""A DDPG/TD3 actor's file gives the bounded action itself, whatever the user's actor ends in.

The contract says `actor.keras` loads in plain Keras and gives the action within the bounds. The preset's
actor does by construction (tanh, then a Rescaling to the bounds); a user's `build_actor` need not, and
`predict` clips its output, as SB3 does. Such an actor is saved with a clip to the bounds after it, made of
built-in float32 layers (safe mode loads it), the save records the clip's layer names (actor_clip.json), and
our own load takes the clip off again, so training resumes on the network that was trained (a clip inside
it would stop the gradient outside the bounds).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import keras
import numpy as np

from agents import saving
from agents.deep import model_files

CLIP_FILE = "actor_clip.json"
CLIP_LAYERS = ("to_unit_box", "clip_unit_box", "from_unit_box")
"""The clip's layers: to [0, 1] per action, ReLU(max 1), back to the bounds (suffixed if a name is taken)."""

_RANGES: dict[str, tuple[float, float]] = {
    "tanh": (-1.0, 1.0),
    "hard_tanh": (-1.0, 1.0),
    "softsign": (-1.0, 1.0),
    "sigmoid": (0.0, 1.0),
    "hard_sigmoid": (0.0, 1.0),
}
"""Keras activations by name and the interval they map every input into."""


def in_space(actions: np.ndarray, space: gym.spaces.Box) -> np.ndarray:
    """Actions as a Box's env takes them: clipped to its own bounds in its own dtype (a float64 bound such
    as -0.3 rounds below itself in float32, and an action clipped to that fell outside the space); for an
    integer Box the nearest whole actions (a cast truncates: 2.9 went as 2). What an agent stores and learns
    from is its own float action."""
    if space.dtype.kind != "f":
        return np.clip(np.rint(actions), space.low, space.high).astype(space.dtype)
    return np.clip(actions.astype(space.dtype), space.low, space.high)


def output_interval(model: keras.Model) -> tuple[np.ndarray, np.ndarray] | None:
    """(low, high) that the model's output provably stays within, read off its last layers: a bounded Keras
    activation, then any Rescalings, all computed in float32. None when no such bound can be read (a linear or
    ReLU output, a bfloat16 layer whose rounding may cross a bound, a layer called more than once)."""
    tensor = model.outputs[0]
    scale, offset = np.float64(1.0), np.float64(0.0)  # output = scale * inner + offset
    while True:
        layer = model_files.producer(tensor)
        if layer is None or len(getattr(layer, "_inbound_nodes", ())) != 1:
            return None  # called twice: its .input is the first call's, not necessarily this one's
        if getattr(getattr(layer, "dtype_policy", None), "compute_dtype", None) != "float32":
            return None
        if isinstance(layer, keras.layers.Rescaling):
            s = np.asarray(layer.scale, np.float64)
            scale, offset = scale * s, offset + scale * np.asarray(layer.offset, np.float64)
            tensor = layer.input
            continue
        activation = getattr(layer, "activation", None)
        name = getattr(activation, "__name__", None)
        if name not in _RANGES or keras.activations.get(name) is not activation:
            return None
        a, b = (scale * v + offset for v in _RANGES[name])
        return np.minimum(a, b), np.maximum(a, b)


def is_bounded(model: keras.Model, low: np.ndarray, high: np.ndarray) -> bool:
    """Whether the model's output provably lies within [low, high], to float32 rounding (an ulp or so)."""
    interval = output_interval(model)
    if interval is None:
        return False
    slack = 1e-6 * np.maximum(1.0, np.abs(high - low))
    return bool(np.all(interval[0] >= low - slack) and np.all(interval[1] <= high + slack))


def clip_names(model: keras.Model) -> list[str]:
    """CLIP_LAYERS, each suffixed until no layer of `model` has the name."""
    taken = {layer.name for layer in model.layers}
    names = []
    for name in CLIP_LAYERS:
        candidate, i = name, 1
        while candidate in taken:
            candidate, i = f"{name}_{i}", i + 1
        names.append(candidate)
    return names


def with_clip(model: keras.Model, low: np.ndarray, high: np.ndarray, names: list[str]) -> keras.Model:
    """The model, then its output clipped to [low, high] per action (the same layer objects, three more).

    In float32 the last step's top, fl(width + low), can land an ulp above `high`: the width is lowered an
    ulp at a time until it does not, so the file's action is within the bounds exactly."""
    low32, high32 = np.asarray(low, np.float32).reshape(-1), np.asarray(high, np.float32).reshape(-1)
    width = high32 - low32
    for i in range(len(width)):
        while np.float32(width[i] + low32[i]) > high32[i]:
            width[i] = np.nextafter(width[i], np.float32(0))
    inverse = 1.0 / width  # > 0: DDPG refuses a Box whose high is not above its low
    unit = keras.layers.Rescaling(inverse.tolist(), offset=(-low32 * inverse).tolist(), name=names[0],
                                  dtype="float32")(model.outputs[0])  # fmt: skip
    unit = keras.layers.ReLU(max_value=1.0, name=names[1], dtype="float32")(unit)
    out = keras.layers.Rescaling(width.tolist(), offset=low32.tolist(), name=names[2], dtype="float32")(unit)
    return keras.Model(model_files.inputs_of(model), out, name=model.name)


def without_clip(model: keras.Model, names: Any, source: str) -> keras.Model:
    """A loaded actor without the clip `with_clip` added under `names` (as it was trained)."""
    kinds = (keras.layers.Rescaling, keras.layers.ReLU, keras.layers.Rescaling)
    last = model.layers[-3:]
    if (
        not isinstance(names, list)
        or [layer.name for layer in last] != names
        or not all(isinstance(layer, kind) for layer, kind in zip(last, kinds, strict=False))
    ):
        raise ValueError(f"{source} names a clip the saved actor does not end in")
    return keras.Model(model_files.inputs_of(model), model.get_layer(names[0]).input, name=model.name)


def actor_to_save(actor: keras.Model, low: np.ndarray, high: np.ndarray, folder: Path) -> keras.Model:
    """The actor as actor.keras holds it: itself when bounded by construction, else with a clip after it,
    whose layer names CLIP_FILE in `folder` records for the load."""
    if is_bounded(actor, low, high):
        return actor
    names = clip_names(actor)
    saving.write_json(folder / CLIP_FILE, {"layers": names})
    return with_clip(actor, low, high, names)


def loaded_actor(actor: keras.Model, folder: Path) -> keras.Model:
    """The actor a save in `folder` was trained as: without the clip its CLIP_FILE names, if it has one."""
    record = folder / CLIP_FILE
    if not record.is_file():
        return actor
    return without_clip(actor, saving.read_json(record).get("layers"), str(record))

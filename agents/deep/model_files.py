"""A network's files: `.keras` models (safe mode on load) and the named arrays of weights and optimiser state.

Saving refuses a model Keras could not load back; loading names the file and the reason. Every array is
checked against the network it is restored into before anything is assigned, so a bad save changes nothing.
"""

from __future__ import annotations

import warnings
import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import keras
import numpy as np

from agents import saving


class Network:
    """An agent's network attribute (`agent.actor`, `.q_network`, ...): the keras.Model in use; assigning
    another model is refused by name. Why: the agent's traced update, optimiser state, numpy copy for acting
    and target networks all belong to the model it was built with, so a new one would be silently ignored.
    The agent itself swaps in loaded networks with `install`."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name, self.key = name, f"_network_{name}"

    def __get__(self, agent: Any, owner: type | None = None) -> Any:
        if agent is None:
            return self
        try:
            return agent.__dict__[self.key]
        except KeyError:
            raise AttributeError(f"{type(agent).__name__} has no {self.name} yet") from None

    def __set__(self, agent: Any, model: Any) -> None:
        current = agent.__dict__.get(self.key)
        if current is not None and model is not current:
            raise AttributeError(
                f"{type(agent).__name__}.{self.name} cannot be replaced (the agent's update, optimiser and "
                f"acting are built on its model): copy weights in with agent.{self.name}.set_weights("
                "model.get_weights()), or override the build method in a subclass"
            )
        agent.__dict__[self.key] = model


def install(agent: Any, **models: keras.Model) -> None:
    """Set the agent's networks, replacing any it had (a load's)."""
    for name, model in models.items():
        slot = getattr(type(agent), name, None)
        if isinstance(slot, Network):
            agent.__dict__[slot.key] = model
        else:  # a subclass's network of its own name, without the guard
            setattr(agent, name, model)


class Retrace:
    """Which trainable weights an agent's traced update steps: a layer frozen (`trainable = False`) between
    two learn() calls is seen at the next one's first update, which the agent then traces anew (a traced
    graph keeps the weights it was traced with). Checked once a learn(): reading the set costs about 40 us.
    The learn() is told by its count (`Agent.learn`), so one that ended in an error (Ctrl-C) counts too."""

    def __init__(self, models: list[keras.Model], optimizers: list[keras.optimizers.Optimizer]) -> None:
        self.models, self.optimizers, self.checked_in = models, optimizers, None
        self.key = self._key()

    def _key(self) -> tuple[int, ...]:
        return tuple(id(v) for model in self.models for v in model.trainable_variables)

    def stale(self, learn: int) -> bool:
        """True (once) when the set changed since the update was made for it, checked at the first update of
        each learn() (`learn`: its count); a weight made trainable that no optimiser was built on is refused
        by name, at every learn() until it is frozen again."""
        if learn == self.checked_in:
            return False
        key = self._key()
        known = {id(v) for optimizer in self.optimizers for v in optimizer._trainable_variables}
        new = [v for model in self.models for v in model.trainable_variables if id(v) not in known]
        if new:
            raise ValueError(
                f"weight {new[0].path!r} was made trainable after the agent was built, so no optimiser has "
                "state for it: set trainable=False in build_* only on layers that stay frozen"
            )
        changed, self.key, self.checked_in = key != self.key, key, learn
        return changed


def save_model(model: keras.Model, path: Path) -> None:
    """`model.save(path)`, refused first if Keras could not load the file back (`check_loadable`).

    Keras would write such a model without complaint, and the save could then never be loaded, even in
    the same process; refused here, inside the atomic save, the previous save stays as it was.
    """
    check_loadable(model, f"cannot save {model.name!r}")
    model.save(path)
    states = _seed_states(model)
    if states:  # Dropout's draws: the .keras file does not keep them, and a load would draw a new seed
        np.savez(_seeds_file(path), *[state.numpy() for state in states])


SHARED_FILE = "shared_layers.json"
"""The layers that are one object in several of a save's models: each `.keras` file holds its own copy."""


def save_models(models: dict[str, keras.Model], folder: Path) -> None:
    """Each model as NAME.keras, and which layers they share (a torso common to an actor and a critic, say)
    in shared_layers.json, so that `load_models` ties the copies back into one layer and training resumes
    exactly; without it the loaded networks would train two torsos apart. A layer shared from inside a
    nested model is not tied: a warning says so, as the save is still good."""
    for name, model in models.items():
        save_model(model, folder / f"{name}.keras")
    top: dict[int, dict[str, str]] = {}
    anywhere: dict[int, set[str]] = {}
    for name, model in models.items():
        for layer in model.layers:
            if not isinstance(layer, keras.layers.InputLayer):
                top.setdefault(id(layer), {})[name] = layer.name
        for layer in layers_of(model)[1:]:
            if not isinstance(layer, keras.layers.InputLayer):  # two models may start from one Input
                anywhere.setdefault(id(layer), set()).add(name)
    shared = [names for names in top.values() if len(names) > 1]
    tied = {  # what tying a shared top-level layer ties: it and everything inside it
        id(inner) for names in shared for model, name in names.items()
        for inner in layers_of(models[model].get_layer(name))
    }  # fmt: skip
    nested = [key for key, owners in anywhere.items() if len(owners) > 1 and key not in tied]
    if nested:
        warnings.warn(
            f"{len(nested)} layer(s) shared between {sorted(set().union(*(anywhere[k] for k in nested)))} "
            "from inside a nested model: a load gives each network its own copy",
            stacklevel=3,
        )
    if shared:
        saving.write_json(folder / SHARED_FILE, {"shared": shared})


def load_models(folder: Path, names: Iterable[str]) -> dict[str, keras.Model]:
    """What `save_models` wrote: the models, each shared layer one object again (the first model's)."""
    models = {name: load_model(folder / f"{name}.keras") for name in names}
    path = folder / SHARED_FILE
    if not path.is_file():  # nothing shared, or a save older than this file
        return models
    swaps: dict[str, dict[str, Any]] = {}
    try:
        for group in saving.read_json(path)["shared"]:
            (owner, name), *copies = group.items()
            layer = models[owner].get_layer(name)
            for model, copy_name in copies:
                copy = models[model].get_layer(copy_name)
                if not _same_layer(layer, copy):
                    raise ValueError(f"{model}'s layer {copy_name!r} is not a copy of {owner}'s {name!r}")
                swaps.setdefault(model, {})[copy_name] = layer
        for model, swap in swaps.items():  # rebuilt on the same layer objects, the shared ones swapped in
            models[model] = keras.models.clone_model(
                models[model], clone_function=lambda layer, s=swap: s.get(layer.name, layer)
            )
    except (KeyError, TypeError, AttributeError, ValueError) as e:
        raise ValueError(f"{path} does not fit the saved models: {e}") from None
    return models


def _same_layer(a: Any, b: Any) -> bool:
    """Whether b is a's saved copy: the same class, configuration (but the name) and weights."""
    config_a, config_b = dict(a.get_config(), name=None), dict(b.get_config(), name=None)
    if type(a) is not type(b) or config_a != config_b:
        return False
    wa, wb = a.get_weights(), b.get_weights()
    return len(wa) == len(wb) and all(np.array_equal(x, y) for x, y in zip(wa, wb, strict=True))


def _seed_states(model: keras.Model) -> list[Any]:
    """The state variables of the random-number generators in a model's layers (Dropout, GaussianNoise)."""
    return [gen.state for layer in layers_of(model) for gen in getattr(layer, "_seed_generators", [])]


def _seeds_file(path: Path) -> Path:
    return path.with_name(f"{path.stem}.seeds.npz")


def check_loadable(model: keras.Model, context: str, classes: bool = True) -> None:
    """Refuse a model with a layer class that is neither Keras's own nor registered (unless `classes` is
    False), or a layer function (an activation) Keras cannot name: an unregistered Python function,
    `tf.nn.relu`, a lambda. The agents check functions at construction, where DQN's and DDPG's target copies
    would fail inside Keras, and everything at every save."""
    layers = layers_of(model)
    lambdas = [layer.name for layer in layers if isinstance(layer, keras.layers.Lambda)]
    if lambdas:
        raise ValueError(
            f"{context}: layer {lambdas[0]!r} is a Lambda, which keras.saving.load_model refuses in safe mode"
            " (and a target network's clone with it); use built-in layers or a registered layer class"
        )
    checked = layers if classes else []
    unregistered = sorted({type(layer).__name__ for layer in checked if not _loadable(type(layer))})
    if unregistered:
        raise ValueError(
            f"{context}: {unregistered[0]} is not registered with Keras, so the file could not be loaded; "
            "decorate it with @keras.saving.register_keras_serializable()"
        )
    for layer in layers:
        for attr in ("activation", "recurrent_activation"):
            function = getattr(layer, attr, None)
            if not callable(function):
                continue
            try:
                keras.activations.deserialize(keras.activations.serialize(function))
            except Exception:  # Keras raises TypeError, OSError (a lambda's source), ...
                name = getattr(function, "__name__", repr(function))
                raise ValueError(
                    f"{context}: layer {layer.name!r} has the activation {name}, which Keras cannot load "
                    "back from a file; use its name ('relu') or keras.activations.relu, or register it "
                    "with @keras.saving.register_keras_serializable()"
                ) from None


def producer(tensor: Any) -> Any:
    """The layer (or nested model) whose call made the Keras tensor `tensor`; None for an input."""
    return getattr(getattr(tensor, "_keras_history", None), "operation", None)


def inputs_of(model: keras.Model) -> Any:
    """What a model made from `model`'s inputs is built on: its one input alone, since a list of one makes
    Keras warn at every call that the structure of the inputs does not match."""
    return model.inputs[0] if len(model.inputs) == 1 else model.inputs


def layers_of(layer: Any) -> list[Any]:
    """`layer` and every layer nested in it."""
    return [layer, *(inner for child in getattr(layer, "layers", []) for inner in layers_of(child))]


NOISE_LAYERS = (
    keras.layers.Dropout,
    keras.layers.AlphaDropout,
    keras.layers.GaussianDropout,
    keras.layers.GaussianNoise,
)
"""Layers that add noise only when called with training=True (Dropout's spatial forms subclass it)."""


def acts_otherwise_in_training(model: keras.Model) -> bool:
    """True when `model` computes otherwise with training=True: a noise layer, or a BatchNormalization that
    Keras updates (a frozen one, as normalize_observations makes, runs in inference mode either way)."""
    return any(
        isinstance(layer, NOISE_LAYERS)
        or (isinstance(layer, keras.layers.BatchNormalization) and layer.trainable)
        for layer in layers_of(model)
    )


def _loadable(cls: type) -> bool:
    if cls.__module__.split(".")[0] == "keras":
        return True
    return keras.saving.get_registered_object(keras.saving.get_registered_name(cls)) is cls


def load_model(path: Path) -> keras.Model:
    """A `.keras` file loaded with safe mode on: a Lambda layer or other stored code is refused, never run."""
    if not path.is_file():
        raise ValueError(f"{path} is missing")
    if not zipfile.is_zipfile(path):  # Keras' own word for a cut file is "File not found"
        raise ValueError(f"{path} is not a .keras archive (a zip file): it is truncated or damaged")
    try:
        model = keras.saving.load_model(path, compile=False, safe_mode=True)
    except Exception as e:  # Keras raises many types for bad files; name the file, keep the reason
        reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ValueError(f"{path} cannot be loaded as a Keras model: {reason[:300]}") from None
    states = _seed_states(model)
    if states and _seeds_file(path).is_file():  # saves before 2026-12-24 have none: the loaded draws stand
        arrays = saving.load_npz(_seeds_file(path))
        saved = [arrays.get(f"arr_{i}") for i in range(len(states))]
        if len(arrays) != len(states) or any(
            a is None or a.shape != tuple(s.shape) for a, s in zip(saved, states, strict=True)
        ):
            raise ValueError(f"{_seeds_file(path)} does not fit the model in {path.name}")
        for state, value in zip(states, saved, strict=True):
            state.assign(value)
    return model


def optimizer_arrays(
    prefix: str, optimizer: keras.optimizers.Optimizer, pool: list[Any]
) -> dict[str, np.ndarray]:
    """An optimiser's state (iteration count, slots) as named arrays for an .npz file, and which of `pool`
    (the agent's weights) it was built on: a layer frozen since (trainable=False) keeps its slots."""
    arrays = {f"{prefix}/{i}": v.numpy() for i, v in enumerate(optimizer.variables)}
    index = {id(v): i for i, v in reversed(list(enumerate(pool)))}  # a shared weight: its first place
    built_on = [index.get(id(v)) for v in optimizer._trainable_variables]
    if None not in built_on:
        arrays[f"{prefix}/built_on"] = np.asarray(built_on, np.int64)
    return arrays


def set_optimizer_arrays(
    prefix: str,
    optimizer: keras.optimizers.Optimizer,
    variables: list[Any],
    arrays: dict[str, np.ndarray] | None,
    pool: list[Any],
) -> None:
    """Build the optimiser for the variables it was saved built on (indices into `pool`; `variables` in a save
    without them, or with no `arrays`), then restore its state, checking every shape first."""
    built_on = None if arrays is None else arrays.get(f"{prefix}/built_on")
    if built_on is not None:
        if (
            built_on.ndim != 1
            or built_on.dtype.kind not in "iu"
            or not all(0 <= i < len(pool) for i in built_on)
        ):
            raise ValueError(f"optimizer state {prefix}/built_on does not fit the networks")
        variables = [pool[int(i)] for i in built_on]
    if not optimizer.built:
        optimizer.build(variables)
    if arrays is None:
        return
    slots = optimizer.variables
    saved = [arrays.get(f"{prefix}/{i}") for i in range(len(slots))]
    for i, (slot, value) in enumerate(zip(slots, saved, strict=True)):
        if value is None or tuple(value.shape) != tuple(slot.shape):
            raise ValueError(f"optimizer state {prefix}/{i} is missing or has the wrong shape")
    for slot, value in zip(slots, saved, strict=True):
        slot.assign(value)


def weight_arrays(prefix: str, model: keras.Model) -> dict[str, np.ndarray]:
    """A model's weights as named arrays (target networks, whose architecture is their online twin's)."""
    return {f"{prefix}/{i}": w.numpy() for i, w in enumerate(model.weights)}


def set_weight_arrays(prefix: str, model: keras.Model, arrays: dict[str, np.ndarray], source: str) -> None:
    """Restore what `weight_arrays` wrote, refusing arrays that do not fit the model."""
    values = [arrays.get(f"{prefix}/{i}") for i in range(len(model.weights))]
    if any(v is None or v.shape != tuple(w.shape) for v, w in zip(values, model.weights, strict=True)):
        raise ValueError(f"{source} does not fit the network {model.name!r}")
    for v, w in zip(values, model.weights, strict=True):
        w.assign(v)

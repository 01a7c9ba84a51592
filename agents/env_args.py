"""The env's make() keyword arguments a save keeps, so that `load_agent(path)` remakes the env it trained on,
and their reading back."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np


def plain_json(value: Any) -> Any:
    """`value` in JSON's types: numpy scalars and arrays, tuples and str-keyed dicts converted, so that an env
    made with `map_seed=np.int64(7)` or `desc=tuple(rows)` is saved as made. TypeError for anything else."""
    if isinstance(value, np.generic | np.ndarray):
        value = value.tolist()
    if isinstance(value, float) and not np.isfinite(value):
        raise TypeError("JSON has no infinity or NaN")
    if value is None or isinstance(value, bool | int | float | str):
        return value
    if isinstance(value, list | tuple):
        return [plain_json(v) for v in value]
    if isinstance(value, dict) and all(isinstance(k, str) for k in value):
        return {k: plain_json(v) for k, v in value.items()}
    raise TypeError(f"a {type(value).__name__} has no JSON form")


def saved_env_kwargs(folder: Path, config: dict[str, Any]) -> dict[str, Any]:
    """The env arguments a save keeps, refusing a save whose env was made with some it could not keep."""
    unsaved = config.get("env_kwargs_unsaved") or []
    if unsaved:
        raise ValueError(
            f"the save at {folder} was trained on an env made with arguments a save cannot keep "
            f"({', '.join(map(str, unsaved))}): pass that env to load it"
        )
    return dict(config.get("env_kwargs", {}))


def env_kwargs_json(env: gym.Env) -> dict[str, Any]:
    """The env's make() keyword arguments, kept so `load_agent(path)` can remake the same env, and the
    names of those JSON cannot hold (an object, a function), for which a load must be given the env."""
    spec = getattr(env, "spec", None)
    kwargs = dict(spec.kwargs) if spec is not None else {}
    kwargs.pop("render_mode", None)
    # make(id, max_episode_steps=N) keeps N in the spec, not in its kwargs: without it a load would train
    # and evaluate on the registered time limit instead.
    registered = gym.registry.get(spec.id) if spec is not None else None
    if registered is not None and spec.max_episode_steps != registered.max_episode_steps:
        kwargs["max_episode_steps"] = spec.max_episode_steps
    kept, unsaved = {}, []
    for name, value in kwargs.items():
        try:
            kept[name] = plain_json(value)
        except TypeError:  # unless the registration's own (a function survives gym.make's deep copy)
            if registered is None or registered.kwargs.get(name) is not value:
                unsaved.append(name)
    return {"env_kwargs": kept, "env_kwargs_unsaved": unsaved}

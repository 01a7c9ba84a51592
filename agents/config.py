"""Hyperparameter dataclasses: checked on construction, typed from text for the command line."""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any, Literal

import numpy as np

MAX_SEED = 2**32
"""The deep agents' seeds are below it: Keras's keras.utils.set_random_seed takes no larger."""


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _coerce(owner: str, name: str, kind: Any, value: Any) -> Any:
    """Return `value` as the declared type, or raise naming the field; no silent truncation."""
    if isinstance(value, np.generic):  # np.int64(64), np.float32(0.9): the Python number they hold
        value = value.item()
    origin = typing.get_origin(kind)
    if origin is Literal:
        if value not in typing.get_args(kind):
            choices = ", ".join(repr(c) for c in typing.get_args(kind))
            raise ValueError(f"{owner}: {name}={value!r} is not one of {choices}")
        return value
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(kind)
        if value is None and type(None) in options:
            return None
        kind = next(o for o in options if o is not type(None))
        origin = typing.get_origin(kind)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise TypeError(f"{owner}: {name} must be a sequence of numbers, got {value!r}")
        item = typing.get_args(kind)[0]
        return tuple(_coerce(owner, name, item, v) for v in value)
    if kind is bool:
        if not isinstance(value, (bool,)):
            raise TypeError(f"{owner}: {name} must be true or false, got {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise TypeError(f"{owner}: {name} must be an integer, got {value!r}")
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError(f"{owner}: {name} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"{owner}: {name} must be a finite number, got {value!r}")
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise TypeError(f"{owner}: {name} must be a string, got {value!r}")
        return value
    return value


OTHER_NAMES = {
    "noise_type": ("action_noise", ""),
    "policy_kwargs": ("hidden", "; net_arch=[64, 64] is hidden=[64, 64], activation_fn is activation"),
    "net_arch": ("hidden", ""),
    "exploration_fraction": ("epsilon_decay_steps", ", in env steps, not a fraction of the budget"),
    "exploration_initial_eps": ("epsilon_start", ""),
    "exploration_final_eps": ("epsilon_end", ""),
    "ent_coef": ("entropy_coef", ""),
    "vf_coef": ("value_coef", ""),
}
"""Stable-Baselines3's and rl-zoo3's names of hyperparameters that have another name here, and a note."""


def unknown_name(owner: str, name: str, hints: dict[str, Any]) -> TypeError:
    """The error for an unknown hyperparameter: the known names, and ours where SB3's name is another."""
    ours, note = OTHER_NAMES.get(name, ("", ""))
    said = f" (SB3's and rl-zoo3's {name} is {ours} here{note})" if ours in hints else ""
    return TypeError(f"{owner}: unknown hyperparameter {name!r}{said}; known: {', '.join(sorted(hints))}")


def refuse_sb3_forms(owner: str, values: dict[str, Any]) -> None:
    """SB3's special forms of the off-policy schedule, refused saying what they are here (the plain range
    and type errors named the value, not that it meant something else in SB3)."""
    steps, freq = values.get("gradient_steps"), values.get("train_freq")
    if isinstance(steps, (int, float)) and not isinstance(steps, bool) and steps == -1:
        raise ValueError(
            f"{owner}: gradient_steps=-1 is SB3's 'as many updates as env steps collected': here that is "
            "gradient_steps equal to train_freq"
        )
    noise = values.get("action_noise")
    sigma = getattr(noise, "_sigma", None)  # SB3's NormalActionNoise and OrnsteinUhlenbeckActionNoise
    if sigma is not None and not isinstance(noise, str):
        kind = "ornstein-uhlenbeck" if hasattr(noise, "_theta") else "normal"
        sigmas = np.unique(np.asarray(sigma, np.float64))
        std = f"noise_std={sigmas[0]:g}" if sigmas.size == 1 else "noise_std (one sigma for every dimension)"
        raise TypeError(
            f"{owner}: action_noise={noise!r} is an SB3 noise object: here action_noise names the kind and "
            f"noise_std its sigma in the [-1, 1] action range, as SB3's: action_noise={kind!r}, {std}"
        )
    if isinstance(freq, (tuple, list)):
        raise TypeError(
            f"{owner}: train_freq={freq!r} is SB3's (n, unit) form: here train_freq is n, in env steps, and "
            "training every n episodes is not supported"
        )


def make_config(cls: type, owner: str, values: dict[str, Any]) -> Any:
    """Build the dataclass `cls` from keyword values, refusing unknown names and wrong types."""
    hints = _hints(cls)
    unknown = sorted(set(values) - set(hints))
    if unknown:
        raise unknown_name(owner, unknown[0], hints)
    refuse_sb3_forms(owner, values)
    checked = {name: _coerce(owner, name, hints[name], v) for name, v in values.items()}
    config = cls(**checked)
    check = getattr(config, "check", None)
    if check is not None:
        check(owner)  # messages name the agent the user made, not its config class
    return config


def to_json(config: Any) -> dict[str, Any]:
    """Every field with defaults filled in; tuples become lists so the dict is JSON-serialisable."""
    out = dataclasses.asdict(config)
    return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}


def parse_value(cls: type, owner: str, name: str, text: str) -> Any:
    """Turn the text of `--set name=text` into the field's declared type."""
    hints = _hints(cls)
    if name not in hints:
        raise unknown_name(owner, name, hints)
    kind = hints[name]
    options = typing.get_args(kind) if typing.get_origin(kind) in (typing.Union, types.UnionType) else ()
    if text.lower() in ("none", "null") and type(None) in options:
        return None
    if options:
        kind = next(o for o in options if o is not type(None))
    origin = typing.get_origin(kind)
    try:
        if kind is bool:
            lowered = text.lower()
            if lowered not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError(text)
            value: Any = lowered in ("true", "1", "yes")
        elif kind is int:  # 100_000 or 1e5, as learn(1e5) takes it; 1.5 stays refused
            digits = text.replace("_", "")
            value = int(digits) if digits.lstrip("+-").isdigit() else _whole_float(digits)
        elif kind is float:
            value = float(text)
        elif origin is tuple:
            item = typing.get_args(kind)[0]
            inner = text.replace(" ", "")
            if inner[:1] + inner[-1:] in ("[]", "()"):  # the JSON form bench/tune.py's --grid takes
                inner = inner[1:-1]
            value = tuple(item(p) for p in inner.split(",") if p)
        else:
            value = text
    except ValueError:
        label = getattr(kind, "__name__", str(kind))
        raise ValueError(f"{owner}: {name}={text!r} is not a valid {label}") from None
    return _coerce(owner, name, hints[name], value)


def _whole_float(text: str) -> int:
    number = float(text)
    if not (math.isfinite(number) and number.is_integer()):
        raise ValueError(text)
    return int(number)


def positive(owner: str, **values: float) -> None:
    """Raise ValueError naming the first value that is not > 0."""
    for name, value in values.items():
        if not value > 0:
            raise ValueError(f"{owner}: {name} must be > 0, got {value!r}")


def in_unit_interval(owner: str, **values: float) -> None:
    """Raise ValueError naming the first value outside [0, 1]."""
    for name, value in values.items():
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"{owner}: {name} must be in [0, 1], got {value!r}")


def non_negative(owner: str, **values: float) -> None:
    """Raise ValueError naming the first value that is below 0."""
    for name, value in values.items():
        if not value >= 0:
            raise ValueError(f"{owner}: {name} must be >= 0, got {value!r}")


def layer_sizes(owner: str, hidden: tuple[int, ...]) -> None:
    if not hidden or any(units <= 0 for units in hidden):
        raise ValueError(f"{owner}: hidden must be one or more positive layer sizes, got {hidden}")


def activation(owner: str, name: str) -> None:
    """A Keras activation name; Keras is imported only when an agent that needs it is configured."""
    import keras  # here, not at the top: tabular agents import this module and never pay for Keras

    try:
        keras.activations.get(name)
    except ValueError:
        raise ValueError(f"{owner}: activation={name!r} is not a Keras activation") from None


def from_save(
    hyperparameters: dict[str, Any], retired: dict[str, Any], added: dict[str, Any], folder: object
) -> dict[str, Any]:
    """A save's hyperparameters as this version reads them. `retired`: names an older version saved and this
    one dropped, each with the value whose behaviour was kept (any other value is refused). `added`: names
    added since, each with the value an older save, which lacks the name, behaved by."""
    read = {**{k: v for k, v in added.items() if k not in hyperparameters}, **hyperparameters}
    for name, kept in retired.items():
        if name in read and read.pop(name) != kept:
            raise ValueError(f"the save at {folder} uses {name}, which this version no longer has")
    return read


def linear_schedule(start: float, end: float, duration: int, t: int) -> float:
    """`start` moving linearly to `end` over `duration` steps, then `end`; `duration` 0 means `start`."""
    if duration <= 0:
        return start
    return start + (end - start) * min(1.0, t / duration)


def per_state_length(steps: int, per_state: float, n_states: int) -> int:
    """max(steps, per_state x n_states): a length that grows with the state space (epsilon's decay, the
    Gibbs temperature's fall, the tabular presets' budget)."""
    return max(int(steps), round(per_state * n_states))

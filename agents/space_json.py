"""Spaces in a save's config.json: written as JSON, and checked against the env a load is given."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np


def _num(x: float) -> float | str:
    return float(x) if np.isfinite(x) else ("inf" if x > 0 else "-inf")


def space_to_json(space: gym.Space) -> dict[str, Any]:
    if isinstance(space, gym.spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, gym.spaces.Box):
        return {
            "type": "Box",
            "shape": list(space.shape),
            "dtype": str(space.dtype),
            "low": [_num(x) for x in space.low.ravel()],
            "high": [_num(x) for x in space.high.ravel()],
        }
    raise ValueError(f"cannot describe the space {space}: only Discrete and Box are supported")


def check_env_fits(saved: dict[str, Any], env: gym.Env, whose: str = "save's") -> None:
    """Both of the env's spaces against `saved`'s "observation_space" and "action_space" (as JSON)."""
    for what in ("observation", "action"):
        check_space_fits(what, saved[f"{what}_space"], getattr(env, f"{what}_space"), whose)


def check_space_fits(what: str, saved: dict[str, Any], space: gym.Space, whose: str = "save's") -> None:
    """Raise ValueError when the env's `space` is not the one the save was trained on."""
    try:
        current = space_to_json(space)
    except ValueError:
        current = {"type": type(space).__name__}
    keys = ("type", "n", "start") if saved.get("type") == "Discrete" else ("type", "shape", "low", "high")
    differ = [k for k in keys if not _same(saved.get(k), current.get(k))]
    if differ:
        theirs = _describe(current)
        if theirs == _describe(saved):  # the short forms hide it: name the first bound that differs
            bound, mine = differ[0], saved[differ[0]]
            i = next(i for i, (a, b) in enumerate(zip(mine, current[bound], strict=True)) if not _same(a, b))
            theirs += f", whose {bound}[{i}] is {current[bound][i]} where the {whose} is {mine[i]}"
        raise ValueError(f"the {whose} {what} space {_describe(saved)} does not fit the env's {theirs}")


def _same(a: Any, b: Any) -> bool:
    """Equal, or bounds equal to float32's precision (a float64 Box of the same numbers fits)."""
    if a == b:
        return True
    try:
        x, y = np.asarray(a, np.float64), np.asarray(b, np.float64)  # "inf" strings become infinities
    except (TypeError, ValueError):
        return False
    return x.shape == y.shape and bool(np.allclose(x, y, rtol=1e-6, atol=0.0))


def space_json_problem(desc: Any) -> str | None:
    """What keeps `desc` from being what `space_to_json` writes for a Discrete or Box space (or a bare other
    type), as "is not a saved ... space: why"; None when nothing does."""
    if not isinstance(desc, dict) or not isinstance(desc.get("type"), str):
        return "is not a saved Box or Discrete space: no object with a type"
    if desc["type"] == "Discrete" and not all(isinstance(desc.get(k), int) for k in ("n", "start")):
        return "is not a saved Discrete space: n and start must be integers"
    if desc["type"] != "Box":
        return None
    shape, box = desc.get("shape"), "is not a saved Box space:"
    if not (isinstance(shape, list) and all(isinstance(d, int) and d >= 0 for d in shape)):
        return f"{box} its shape must be a list of non-negative integers"
    for bound in ("low", "high"):
        values, size = desc.get(bound), math.prod(shape)
        if not isinstance(values, list) or len(values) != size:
            count = f"{len(values)} values" if isinstance(values, list) else "no list"
            return f"{box} its shape is {shape}, and its {bound} has {count}, not {size}"
        if not all(v in ("inf", "-inf") or type(v) in (int, float) for v in values):  # a bool is no bound
            return f"{box} its {bound} holds something other than numbers, 'inf' and '-inf'"
    return None


def _describe(desc: dict[str, Any]) -> str:
    if desc.get("type") == "Discrete":
        start = f", start={desc['start']}" if desc.get("start") else ""
        return f"Discrete({desc['n']}{start})"
    if desc.get("type") == "Box":
        return f"Box({_bound(desc.get('low'))}, {_bound(desc.get('high'))}, shape={tuple(desc['shape'])})"
    return str(desc.get("type"))


def _bound(values: Any) -> str:
    """A Box bound as gymnasium prints it: one number when all are equal, else the list (cut short)."""
    try:
        numbers = [f"{float(v):g}" for v in values]  # space_to_json writes infinities as "inf", "-inf"
    except (TypeError, ValueError):
        return "?"
    if not numbers:
        return "[]"
    if len(set(numbers)) == 1:
        return numbers[0]
    shown = numbers if len(numbers) <= 8 else [*numbers[:2], "...", numbers[-1]]
    return f"[{', '.join(shown)}]"

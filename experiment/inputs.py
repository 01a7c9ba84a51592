"""What a person types, checked and turned into values: env ids, `--set` pairs, map files, counts.

Every mistake raises an exception whose message names the problem; the CLI prints it as one line and
exits with status 2 (`BAD_INPUT` lists the exception types that mean bad input rather than a bug).
"""

from __future__ import annotations

import difflib
import importlib
import json
import math
import os
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym

import envs  # noqa: F401 - registers RobotMaze-v0
from agents import config as cfg
from agents.registry import lengthening, preset
from experiment.quiet import quiet_agent_class

BAD_INPUT = (ValueError, TypeError, OSError, gym.error.Error, FloatingPointError)


class UsageError(ValueError):
    """Bad input found by the harness itself."""


def check_env_id(env_id: str) -> None:
    """An unknown id is answered with the nearest registered one. gymnasium's `module:EnvId` (as gym.make
    takes it) imports the module that registers a user's own env first, as rl-zoo3's --gym-packages does."""
    module, _, name = env_id.rpartition(":")
    if module:
        try:
            importlib.import_module(module)
        except ImportError as error:
            raise UsageError(f"--env {env_id!r}: cannot import {module!r} ({error})") from None
        if name not in gym.registry:
            raise UsageError(f"--env {env_id!r}: importing {module!r} registered no env {name!r}")
    elif env_id not in gym.registry:
        near = difflib.get_close_matches(env_id, list(gym.registry), n=1, cutoff=0.5)
        hint = (
            f"; did you mean {near[0]!r}?"
            if near
            else "; an env of your own: --env MODULE:ID, MODULE registering it"
        )
        raise UsageError(f"unknown env {env_id!r}{hint}")


def registered_id(env_id: str) -> str:
    """ "module:EnvId" -> "EnvId", the id gym.registry (and a save) knows; a plain id as it is."""
    return env_id.rpartition(":")[2]


def make_env(env_id: str, env_kwargs: dict[str, Any] | None = None, **extra: Any) -> gym.Env:
    """gym.make with the id checked first, and a missing optional dependency named with its install line."""
    check_env_id(env_id)
    try:
        return gym.make(env_id, **(env_kwargs or {}), **extra)
    except gym.error.DependencyNotInstalled:
        if "box2d" in str(gym.spec(registered_id(env_id)).entry_point):
            raise UsageError(
                f'{env_id} needs Box2D: pip install -e ".[box2d]" (or pip install "gymnasium[box2d]")'
            ) from None
        raise


def split_sets(sets: list[str] | dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """`--set` pairs as (hyperparameters, env keyword arguments).

    `desc_file=PATH` reads a RobotMaze map (one row per line) into `desc`; `env.KEY=VALUE` is any other env
    argument, VALUE read as JSON or else as text. Hyperparameter values stay as given (typed later).
    """
    pairs = sets.items() if isinstance(sets, dict) else map(_split, sets)
    hyperparameters: dict[str, Any] = {}
    env_kwargs: dict[str, Any] = {}
    for key, value in pairs:
        if key == "desc_file":
            env_kwargs["desc"] = read_map(value)
        elif key.startswith("env."):
            env_kwargs[key[4:]] = json_or_text(value) if isinstance(value, str) else value
        else:
            hyperparameters[key] = value
    return hyperparameters, env_kwargs


def refuse_repeated_sets(sets: list[str]) -> None:
    """A key given to --set twice (or --map with desc_file=): the last would win without a word."""
    keys = [{"env.desc": "desc_file"}.get(key, key) for key, _ in map(_split, sets)]  # one map, either way
    twice = next((key for i, key in enumerate(keys) if key in keys[:i]), None)
    if twice == "desc_file":
        raise UsageError(
            "the maze map is given twice (--map PATH, --set desc_file=PATH and --set env.desc=[...] each "
            "give it): give it once"
        )
    if twice is not None:
        raise UsageError(f"--set {twice} is given twice: give it once")


def typed(agent: str, hyperparameters: dict[str, Any]) -> dict[str, Any]:
    """Text values typed by the agent's Config (unknown names and bad values refused); others as they are."""
    cls = quiet_agent_class(agent)
    return {
        k: cfg.parse_value(cls.Config, cls.__name__, k, v) if isinstance(v, str) else v
        for k, v in hyperparameters.items()
    }


def _split(item: str) -> tuple[str, str]:
    key, sep, value = item.partition("=")
    if not sep or not key.strip():
        raise UsageError(f"--set takes KEY=VALUE, got {item!r}")
    return key.strip(), value.strip()


PYTHON_WORDS = {"True": True, "False": False, "None": None}
"""Python's spellings of JSON's true, false and null: `env.is_slippery=False` must not be the string "False"
(truthy), as the hyperparameters' own parser already reads it."""


def json_or_text(text: str) -> Any:
    if text in PYTHON_WORDS:
        return PYTHON_WORDS[text]
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def read_map(path: str | os.PathLike) -> list[str]:
    """A maze map file: one row per line; blank lines and trailing spaces ignored."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"no map file at {path}")
    return [row for row in (line.rstrip() for line in Path(path).read_text().splitlines()) if row]


def integer(text: str) -> int:
    """A count flag's value: 50000, 50_000 or 5e4 (as SB3 users write budgets, and `learn(5e4)` takes), not
    2.5. Named for argparse's message: "invalid integer value: '2.5'"."""
    try:
        return int(text)
    except ValueError:
        number = float(text)  # a ValueError here is argparse's too
        if not (math.isfinite(number) and number.is_integer()):
            raise ValueError(text) from None
        return int(number)


def positive_count(flag: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise UsageError(f"{flag} must be a positive integer, got {value!r}")
    return value


def refuse(given: dict[str, Any], why: str) -> None:
    """Options that mean nothing in this mode are refused rather than silently ignored."""
    for flag, value in given.items():
        if value is not None:
            raise UsageError(f"{flag} {why}")


def parse_seeds(text: str) -> list[int]:
    """ "0-4" -> [0, 1, 2, 3, 4]; "1,3,7" -> [1, 3, 7]; the two mixed: "0-2,9"."""
    if not text.strip():
        raise ValueError(f"--seeds {text!r} names no seed")
    seeds: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            raise ValueError(f"--seeds {text!r} has an empty item between commas")
        try:
            if "-" in part[1:]:
                lo, hi = (int(x) for x in part.split("-", 1))
                if hi < lo:
                    raise ValueError
                seeds.extend(range(lo, hi + 1))
            else:
                seeds.append(int(part))
        except ValueError:
            raise ValueError(f"--seeds {text!r}: use a range such as 0-4 or a list such as 1,3,7") from None
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds {text!r} names a seed twice")
    if min(seeds) < 0:
        raise ValueError(f"--seeds {text!r}: seeds are non-negative integers")
    return seeds


def map_files(sets: list[str], grid_paths: list[str]) -> dict[str, list[str]]:
    """Every map file of a sweep's plan (`--map` and `--set desc_file=` in `sets`, the values of `--grid
    desc_file=` in `grid_paths`), with its rows."""
    paths = [v.strip() for k, _, v in (item.partition("=") for item in sets) if k.strip() == "desc_file"]
    return {path: read_map(path) for path in [*paths, *grid_paths]}


def check_map_files(recorded: dict[str, list[str]]) -> None:
    """A resumed sweep must read the maps its finished runs were trained on, not an edited file."""
    for path, rows in recorded.items():
        try:
            same = read_map(path) == rows
        except OSError:
            same = False
        if not same:
            raise UsageError(
                f"the map file {path} is gone or has changed since this sweep began (from this folder): "
                "put it back as it was to resume, or start a new sweep"
            )


def refuse_changed_meaning(agent: str, env: str, hyperparameters: dict[str, Any]) -> None:
    """A sweep planned before 2026-12-25 whose values mean something else since: its redone runs would not
    train as its finished ones did, so its resume is refused (a new sweep, or the older version, ends it)."""
    given = preset(agent, env)["hyperparameters"]
    changed = [f"{key.removesuffix('_per_state')}_steps" for key in lengthening(given, hyperparameters)]
    values = {**given, **hyperparameters}
    if (
        agent == "tabular-actor-critic"
        and values.get("credit") == "inverse"
        and "inverse_credit_floor" not in values
    ):
        changed.append("credit='inverse' (no longer floored at 1/2 by default)")
    if changed:
        raise UsageError(
            f"this sweep was planned before 2026-12-25, and its {changed[0]} means something else since: its "
            "unfinished runs would not train as its finished ones did; start a new sweep for them"
        )


class NeverUpdates(UserWarning):
    """A run whose budget ends within `learning_starts`: random actions throughout, and no update."""


def warn_if_never_updated(starts: Any, end: int, what: str = "the run ends") -> bool:
    """Warn when `end` (the last step) is within `learning_starts`, and say whether it did: rl-zoo3's
    Pendulum entries wait 10,000 steps, so `--timesteps 2000` measured the untrained actor without a word."""
    never = isinstance(starts, int) and not isinstance(starts, bool) and starts >= end
    if never:
        warnings.warn(
            f"learning_starts={starts} and {what} at step {end}: the agent acts at random and never updates "
            "(a budget above learning_starts, or --set learning_starts=N below it, learns)",
            NeverUpdates,
            stacklevel=2,
        )
    return never


def planned_learning_starts(agent: str, env: str, hyperparameters: dict[str, Any]) -> Any:
    """learning_starts as a run of `agent` on `env` with these hyperparameters will have it (None: none)."""
    used = {**preset(agent, env)["hyperparameters"], **hyperparameters}
    return used.get("learning_starts", getattr(quiet_agent_class(agent).Config, "learning_starts", None))

"""What an agent checks of its env and its arguments, each refusal naming the value and where it came from.

A space is checked once, at construction; what the env returns (observations, rewards) at every step of the
agents that step their own env (tabular, DQN, DDPG, TD3), before any learning sees it. ActorCritic checks a
Discrete index at every step (agents/deep/rollout.py) and non-finite numbers once a rollout is full or its
learn() returns.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np


def check_count(name: str, value: Any) -> int:
    """A positive whole number; a float with no fraction (`learn(1e5)`, as SB3 users write) counts as one."""
    whole = isinstance(value, (float, np.floating)) and math.isfinite(value) and float(value).is_integer()
    if isinstance(value, bool) or not (isinstance(value, (int, np.integer)) or whole) or value <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


SB3_POLICIES = frozenset({"MlpPolicy", "CnnPolicy", "MultiInputPolicy"})


def check_positionals(owner: str, args: tuple[Any, ...], kwargs: dict[str, Any]) -> None:
    """SB3's `DQN("MlpPolicy", env)` is refused naming its policy string, where Python's error would only
    count the arguments (a subclass's own positional parameters are its business)."""
    env_follows = len(args) > 1 or "env" in kwargs
    if env_follows and isinstance(args[0], str) and args[0] in SB3_POLICIES:
        raise TypeError(
            f"{owner}({args[0]!r}, env): Stable-Baselines3's policy string has no place here: pass the env "
            f"alone, {owner}(env, seed=..., **hyperparameters), and set the network with hidden= and "
            "activation= or by overriding build_* in a subclass"
        )


def check_space(owner: str, what: str, space: gym.Space, *kinds: type[gym.Space]) -> None:
    """Refuse a space an agent cannot handle, naming it: "DQN needs a Discrete action space, got ...".

    A Box must have a feature axis for a layer to take (not shape ()) and no axis of size 0 (a layer of no
    units: oneDNN aborts the process on it, with no Python error)."""
    empty = isinstance(space, gym.spaces.Box) and (space.shape == () or 0 in space.shape)
    if not isinstance(space, kinds) or empty:  # an empty Box where no Box is taken: the kinds it needs
        box_taken = empty and gym.spaces.Box in kinds
        names = "Box (shape (n,) or more, n >= 1)" if box_taken else " or ".join(k.__name__ for k in kinds)
        raise ValueError(f"{owner} needs a {names} {what} space, got {space}")


def check_observation_input(what: str, shape: tuple[int | None, ...], space: gym.Space) -> None:
    """A model's observation input (`shape`, without the batch axis) against the env's observations, so a
    misfit is named before the agent first calls the model (Keras would name only an internal probe batch).
    A Discrete observation comes as its index (shape ()); a Box's must match its shape (None fits any)."""
    if isinstance(space, gym.spaces.Discrete) and shape != ():
        raise ValueError(
            f"the {what} takes inputs of shape {(None, *shape)}; a Discrete observation comes as its index, "
            "a batch of shape (batch,): start it with keras.Input(shape=(), dtype='int64')"
        )
    fits = len(shape) == len(space.shape) and all(
        m in (None, s) for m, s in zip(shape, space.shape, strict=False)
    )
    if isinstance(space, gym.spaces.Box) and not fits:
        raise ValueError(
            f"the {what} takes inputs of shape {shape}, the env's observations have shape {space.shape}: "
            f"start it with keras.Input(shape={space.shape})"
        )


def observation_check(space: gym.Space) -> Callable[[Any, int], None]:
    """A check of one observation from the env against `space`, built once: a Discrete index in range (a
    table would take -1 as its last row), a Box observation of the space's shape (a batch of one, or the
    wrong size, would be stored as it came). The step is named in the error."""
    if isinstance(space, gym.spaces.Discrete):
        low, high = int(space.start), int(space.start + space.n)

        def check(obs: Any, step: int) -> None:
            if type(obs) in (int, np.int64) and low <= obs < high:  # the usual case, first: 0.1 us a step
                return
            index = isinstance(obs, (int, np.integer)) or (isinstance(obs, np.ndarray) and obs.shape == ())
            if isinstance(obs, bool) or not index or not low <= obs < high:
                raise ValueError(
                    f"the env returned observation {obs!r} at step {step}: not an index of {space}"
                )

        return check
    shape = getattr(space, "shape", None)

    def check_shape(obs: Any, step: int) -> None:
        if np.shape(obs) != shape:
            got = np.shape(obs)
            raise ValueError(f"the env returned an observation of shape {got} at step {step}, not {space}'s")

    return check_shape


def reward_number(reward: Any, step: int) -> float:
    """The env's reward as a float; one that is not a finite number is refused, naming the step."""
    try:
        number = float(reward)
    except (TypeError, ValueError):  # an array of shape (1,), None, a string of no number
        raise TypeError(
            f"the env returned a reward that is not a number, {reward!r}, at step {step}"
        ) from None
    if not math.isfinite(number):
        raise FloatingPointError(f"the env returned a non-finite reward {number} at step {step}")
    return number


def check_callback(callback: Any) -> None:
    """A callback is f(agent), called after each finished episode: anything else (a list, an SB3
    BaseCallback, an old f(locals, globals)) is refused before a step, not at the first episode's end."""
    try:
        inspect.signature(callback).bind(None)
    except TypeError:  # not callable, or not with one argument
        raise TypeError(
            "callback must be a function f(agent) -> bool | None, called after each finished episode; "
            f"got {callback!r}"
        ) from None
    except ValueError:  # a builtin without a signature: called as it is
        pass


def stops(answer: Any) -> bool:
    """False stops learn(), numpy's too (`np.mean(...) > x`); anything else, None too, goes on."""
    return answer is False or answer is np.False_

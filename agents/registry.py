"""The one table of agents: name -> class (and so its save tag, the class name), presets and loading.

Presets are the rl-zoo idea kept as data: presets/<name>.json maps an env id to hyperparameters, a training
budget and a note of the result they were measured to give.
"""

from __future__ import annotations

import difflib
import importlib
import json
import os
from functools import cache
from pathlib import Path
from typing import Any

import gymnasium as gym

from agents import saving
from agents.base import Agent, env_id, make_env, read_config
from agents.config import per_state_length

AGENTS: dict[str, str] = {
    "actor-critic": "agents.deep.actor_critic:ActorCritic",
    "dqn": "agents.deep.dqn:DQN",
    "q-learning": "agents.tabular.td_control:QLearning",
    "sarsa": "agents.tabular.td_control:Sarsa",
    "expected-sarsa": "agents.tabular.td_control:ExpectedSarsa",
    "tabular-actor-critic": "agents.tabular.actor_critic:TabularActorCritic",
    "ddpg": "agents.deep.ddpg:DDPG",
    "td3": "agents.deep.td3:TD3",
}
"""make_agent's names, each with "module:Class". Modules are imported on first use, so tabular work never
imports TensorFlow."""

CLASSES: dict[str, str] = {target.split(":")[1]: name for name, target in AGENTS.items()}
"""Built-in class name (the tag a save carries in config.json) -> agent name."""


ZOO_NAMES = {"a2c": "actor-critic"}
"""rl-zoo3's and SB3's name of an agent whose name here is another, for the hint of an unknown name."""


def _check_name(name: str) -> str:
    if name not in AGENTS:  # the hint: a class name (QLearning), rl-zoo3's (a2c), else the nearest spelling
        squashed = {n.replace("-", ""): n for n in AGENTS} | ZOO_NAMES
        key = name.lower().replace("-", "").replace("_", "")
        near = [squashed[key]] if key in squashed else difflib.get_close_matches(name, list(AGENTS), n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise ValueError(f"unknown agent {name!r}{hint}; choose from {', '.join(AGENTS)}")
    return name


def agent_class(name: str) -> type[Agent]:
    """The class behind an agent name such as "q-learning"; ValueError listing the names otherwise."""
    module, cls = AGENTS[_check_name(name)].split(":")
    return getattr(importlib.import_module(module), cls)


def is_tabular(name: str) -> bool:
    """True for agents that need no TensorFlow."""
    return AGENTS[_check_name(name)].startswith("agents.tabular.")


def agent_name(agent: Agent | type[Agent]) -> str:
    """The agent name of an agent or class; a subclass of a built-in class gets its parent's name."""
    cls = agent if isinstance(agent, type) else type(agent)
    for klass in cls.__mro__:
        if klass.__name__ in CLASSES and AGENTS[CLASSES[klass.__name__]].startswith(klass.__module__ + ":"):
            return CLASSES[klass.__name__]
    raise ValueError(f"{cls.__name__} is not one of the built-in agents or a subclass of one")


def class_of_save(tag: str) -> type[Agent]:
    """The class a save's config.json names: a built-in one (imported now), or a subclass already imported."""
    if tag in CLASSES:
        return agent_class(CLASSES[tag])
    cls = Agent.registry.get(tag)
    if cls is None:
        raise ValueError(
            f"the save names the agent class {tag!r}, which is not built in: "
            "import the module that defines it, then call its .load()"
        )
    return cls


@cache
def _presets(name: str) -> dict[str, Any]:
    path = Path(__file__).parent / "presets" / f"{name}.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def preset(name: str, env: str | None) -> dict[str, Any]:
    """The tuned preset of agent `name` on env id `env`: {"hyperparameters", "timesteps", "result"}."""
    entry = _presets(_check_name(name)).get(env or "", {})
    return {**entry, "hyperparameters": dict(entry.get("hyperparameters", {}))}


def preset_timesteps(entry: dict[str, Any], env: gym.Env) -> int | None:
    """The preset's budget on `env`: `timesteps`, or `timesteps_per_state` x the env's states if more.

    The tabular presets carry timesteps_per_state 200: their reports were measured at max(50k, 200 x states)
    (bench/tabular_study.py), and a decay of epsilon that lasts 150 x states would not end within 50k steps
    on the default maze's 392 states. None: the entry names no budget.
    """
    if "timesteps" not in entry:
        return None
    space = env.observation_space
    per_state = float(entry.get("timesteps_per_state", 0.0))
    n_states = int(space.n) if isinstance(space, gym.spaces.Discrete) else 0
    return per_state_length(entry["timesteps"], per_state, n_states)


def preset_envs(name: str) -> list[str]:
    """The env ids agent `name` has a preset for."""
    return list(_presets(_check_name(name)))


def with_overrides(preset_hyperparameters: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """A preset's hyperparameters, then the user's `overrides`, without the preset's `lengthening`."""
    dropped = lengthening(preset_hyperparameters, overrides)
    return {**preset_hyperparameters, **dict.fromkeys(dropped, 0.0), **overrides}


def lengthening(preset_hyperparameters: dict[str, Any], overrides: dict[str, Any]) -> list[str]:
    """The preset's `X_per_state` keys whose `X_steps` the user sets alone: a length the user sets is that
    length, though the preset's X_per_state would lengthen it to max(X_steps, X_per_state x states)
    (epsilon's decay, say). Otherwise `epsilon_decay_steps=0` would not keep epsilon constant, as the
    contract says."""
    return [
        key
        for key in preset_hyperparameters
        if key.endswith("_per_state")
        and f"{key.removesuffix('_per_state')}_steps" in overrides
        and key not in overrides
    ]


def make_agent(name: str, env: gym.Env | str, *, seed: int | None = None, **overrides: Any) -> Agent:
    """The agent `name` on `env` with the project's tuned preset for that env id, then `overrides`."""
    cls = agent_class(name)
    env = make_env(env)
    hyperparameters = with_overrides(preset(name, env_id(env))["hyperparameters"], overrides)
    return cls(env, seed=seed, **hyperparameters)


def load_agent(path: str | os.PathLike, env: gym.Env | str | None = None) -> Agent:
    """Load any save, picking the class it names (built-in classes, or subclasses already imported)."""
    folder = saving.resolve_save(path)
    config = read_config(folder)  # its errors name the file already
    try:
        cls = class_of_save(config["class"])
    except ValueError as e:
        raise ValueError(f"{folder}/config.json: {e}") from None
    return cls.load(folder, env=env)

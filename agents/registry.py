"""Agent names, tuned presets (the rl-zoo idea, kept as data in presets/<agent>.json) and loading by save."""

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

AGENTS: dict[str, tuple[str, str]] = {
    "actor-critic": ("agents.actor_critic", "ActorCritic"),
    "dqn": ("agents.dqn", "DQN"),
    "q-learning": ("agents.td_control", "QLearning"),
    "sarsa": ("agents.td_control", "Sarsa"),
    "expected-sarsa": ("agents.td_control", "ExpectedSarsa"),
    "tabular-actor-critic": ("agents.tabular_actor_critic", "TabularActorCritic"),
}
"""make_agent's names and the module and class behind each."""


def agent_class(name: str) -> type[Agent]:
    """The class behind an agent name such as "q-learning"; ValueError listing the names otherwise."""
    if name not in AGENTS:
        near = difflib.get_close_matches(name, list(AGENTS), n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise ValueError(f"unknown agent {name!r}{hint}; choose from {', '.join(AGENTS)}")
    module, cls = AGENTS[name]
    return getattr(importlib.import_module(module), cls)


@cache
def _presets(name: str) -> dict[str, Any]:
    path = Path(__file__).parent / "presets" / f"{name}.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def preset(name: str, env: str | None) -> dict[str, Any]:
    """The tuned preset of agent `name` on env id `env`: {"hyperparameters", "timesteps", "result"}."""
    agent_class(name)
    entry = _presets(name).get(env or "", {})
    return {
        "hyperparameters": dict(entry.get("hyperparameters", {})),
        **{k: v for k, v in entry.items() if k != "hyperparameters"},
    }


def make_agent(name: str, env: gym.Env | str, *, seed: int | None = None, **overrides: Any) -> Agent:
    """The agent `name` on `env` with the project's tuned preset for that env id, then `overrides`."""
    cls = agent_class(name)
    env = make_env(env)
    hyperparameters = {**preset(name, env_id(env))["hyperparameters"], **overrides}
    return cls(env, seed=seed, **hyperparameters)


def load_agent(path: str | os.PathLike, env: gym.Env | str | None = None) -> Agent:
    """Load any save, picking the class it names (built-in classes only, or subclasses already imported)."""
    folder = saving.resolve_save(path)
    saved = read_config(folder)["class"]
    builtin = {cls: module for module, cls in AGENTS.values()}
    if saved in builtin:
        importlib.import_module(builtin[saved])
    cls = Agent.registry.get(saved)
    if cls is None:
        raise ValueError(
            f"{folder}/config.json names the agent class {saved!r}, which is not built in: "
            "import the module that defines it, then call its .load()"
        )
    return cls.load(folder, env=env)

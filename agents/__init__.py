"""keras-actor-critic's agents: `from agents import ActorCritic, DQN, QLearning, ...`.

Agent classes are imported on first use (from the registry's table), so tabular work never pays
TensorFlow's start-up.
"""

from __future__ import annotations

from typing import Any

from agents.base import Agent, Callback, __version__
from agents.evaluation import evaluate
from agents.registry import (
    AGENTS,
    CLASSES,
    agent_class,
    load_agent,
    make_agent,
    preset,
    preset_timesteps,
)

__all__ = [
    "AGENTS",
    "Agent",
    "Callback",
    "__version__",
    "agent_class",
    "evaluate",
    "load_agent",
    "make_agent",
    "preset",
    "preset_timesteps",
    *CLASSES,
]


def __getattr__(name: str) -> Any:
    if name in CLASSES:
        return agent_class(CLASSES[name])
    raise AttributeError(f"module 'agents' has no attribute {name!r}")

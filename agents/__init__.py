"""keras-actor-critic's agents: `from agents import ActorCritic, DQN, QLearning, ...`.

The deep agents are imported on first use, so tabular work never pays TensorFlow's start-up.
"""

from __future__ import annotations

import importlib
from typing import Any

from agents.base import Agent, Callback, __version__
from agents.evaluation import evaluate
from agents.registry import AGENTS, agent_class, load_agent, make_agent, preset

_LAZY = {
    "ActorCritic": "agents.actor_critic",
    "DQN": "agents.dqn",
    "QLearning": "agents.td_control",
    "Sarsa": "agents.td_control",
    "ExpectedSarsa": "agents.td_control",
    "TabularActorCritic": "agents.tabular_actor_critic",
}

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
    *_LAZY,
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'agents' has no attribute {name!r}")

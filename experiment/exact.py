"""The exact check of a run on an env with a known model: its greedy policy's value against the optimum.

RobotMaze-v0 (and gymnasium's FrozenLake, Taxi, CliffWalking) publish their dynamics as `unwrapped.P`, so
the value of the greedy policy (`predict(deterministic=True)` in every state, by policy evaluation) and the
optimum (value iteration) are known exactly. A user's own map is then checked against the truth, not
against a return that could be any distance from the best one.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

import envs
from agents.evaluation import time_limit

TOLERANCE = 1e-6
"""A gap below this is the optimum (both values come from sweeps run to 1e-10)."""
MAX_STATES = 20_000
"""Larger tables are not checked, to keep a run's report quick: on a 12,288-state maze the check takes 1.0 s,
on the random family's largest (800 states) 0.23 s (2026-12-24)."""
START_RESETS = 8
"""Seeded resets that must all give one state for an env without `initial_state_distrib` to be checked."""
CHUNK = 1024
"""States asked of `predict` at a time: a deep agent one-hot encodes each, a (chunk, states) array."""


def _model(agent: Any, env: gym.Env, gamma: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(greedy action per state, start distribution), or None where the env has no usable model."""
    base = env.unwrapped
    obs_space, act_space = base.observation_space, base.action_space
    if not (
        isinstance(getattr(base, "P", None), dict)
        and isinstance(obs_space, gym.spaces.Discrete)
        and isinstance(act_space, gym.spaces.Discrete)
        and int(obs_space.n) <= MAX_STATES
        and 0.0 <= gamma < 1.0
    ):
        return None
    n_states = int(obs_space.n)
    states = np.arange(n_states) + int(obs_space.start)
    chunks = [agent.predict(states[i : i + CHUNK], deterministic=True) for i in range(0, n_states, CHUNK)]
    greedy = np.concatenate([np.asarray(c).reshape(-1) for c in chunks]) - int(act_space.start)
    start = getattr(base, "initial_state_distrib", None)
    if start is None:  # a user's env: the state its resets give, where they all give one
        first = _fixed_start(env, int(obs_space.start), n_states)
        if first is None:
            return None
        start = np.zeros(n_states)
        start[first] = 1.0
    return greedy, np.asarray(start, np.float64)


def _fixed_start(env: gym.Env, first_index: int, n_states: int) -> int | None:
    """The state (as P's index) that every one of a few seeded resets of `env` gives, or None where they
    differ: a start distribution the env does not publish cannot be known. (State 0 was taken for it, and a
    user's env starting elsewhere was checked, and its runs stopped, on another state's values.)"""
    starts = {int(np.asarray(env.reset(seed=seed)[0])) - first_index for seed in range(START_RESETS)}
    start = starts.pop() if len(starts) == 1 else None
    return start if start is not None and 0 <= start < n_states else None


def _gamma(agent: Any) -> float:
    return float(getattr(getattr(agent, "config", None), "gamma", 0.99))


def exact_check(agent: Any, env: gym.Env) -> dict[str, Any] | None:
    """{gamma, optimal_value, greedy_value, gap, optimal} at the env's start, or None without a model.

    Values are discounted with the agent's own gamma (the objective it learns), weighted by the env's start
    distribution. None when the env has no `P` table, its spaces are not Discrete, or gamma is 1 (a greedy
    policy that loops would have no finite value).
    """
    gamma = _gamma(agent)
    model = _model(agent, env, gamma)
    if model is None:
        return None
    greedy, start = model
    optimal = float(start @ envs.solve(env, gamma=gamma)[0])
    value = float(start @ envs.policy_evaluation(env, greedy, gamma=gamma))
    gap = optimal - value
    return {
        "gamma": gamma,
        "optimal_value": optimal,
        "greedy_value": value,
        "gap": gap,
        "optimal": bool(gap < TOLERANCE),
    }


def greedy_episode_return(agent: Any, env: gym.Env) -> float | None:
    """The greedy policy's expected episode return (undiscounted, within the env's time limit): the exact
    value a mean of evaluation episodes estimates. None without a model or a time limit."""
    limit, model = time_limit(env), _model(agent, env, _gamma(agent))
    if model is None or limit is None:
        return None
    greedy, start = model
    return float(start @ envs.horizon_return(env, greedy, limit))


def stop_note(value: float | None) -> str:
    """The return line's note of a run stopped as solved. With a model the stop was the greedy policy's exact
    expected return reaching the threshold (`value`), which the final episodes' sampled mean can still fall
    short of (slippery FrozenLake: worth 0.730, 0.65 over 20 episodes), so the note gives the value."""
    if value is None:
        return " - stopped at the first solved evaluation"
    return f" - stopped when its greedy policy's exact expected return reached the threshold: {value:.3g}"


def exact_line(check: dict[str, Any]) -> str:
    """One line for the run's report."""
    head = f"exact check (value iteration, gamma {check['gamma']:g}): the greedy policy"
    if check["optimal"]:
        return f"{head} is optimal, worth {check['optimal_value']:.2f} from the start"
    return (
        f"{head} is worth {check['greedy_value']:.2f} from the start, {check['gap']:.3g} below the "
        f"optimum's {check['optimal_value']:.2f}"
    )

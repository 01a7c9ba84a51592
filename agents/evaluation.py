"""Evaluation: play whole episodes with an agent's policy, as Stable-Baselines3's evaluate_policy does."""

from __future__ import annotations

import inspect
import warnings
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from agents.base import make_env
from agents.env_checks import check_count

if TYPE_CHECKING:
    from agents.base import Agent

DEFAULT_MAX_EPISODE_STEPS = 10_000
"""Where evaluate cuts an episode of an env with no time limit of its own."""


def evaluate(
    agent: Agent,
    env: gym.Env | str,
    n_episodes: int = 10,
    deterministic: bool = True,
    seed: int | None = None,
    *,
    max_episode_steps: int | None = None,
) -> list[float]:
    """The undiscounted returns of `n_episodes` episodes; with `seed`, episode i resets with seed + i, and a
    stochastic policy samples from a stream of that seed (the agent's own is left where it was).

    An episode is cut after `max_episode_steps` steps; by default the env's own time limit alone cuts it,
    and an env without one is cut at DEFAULT_MAX_EPISODE_STEPS, with a warning, so that a greedy policy
    that loops (CliffWalking-v1 has no limit) cannot hang the call.

    A Stable-Baselines3 model plays too: `deterministic` goes by keyword (its second parameter is a recurrent
    state), and of its `(action, state)` pair the action is played; a recurrent model (a state that is not
    None) is refused, since its state is not carried here. Its sampling is torch's: `seed` does not reach it.
    """
    env = make_env(env)
    n_episodes = check_count("n_episodes", n_episodes)
    if max_episode_steps is not None:
        max_episode_steps = check_count("max_episode_steps", max_episode_steps)
    warn = max_episode_steps is None and time_limit(env) is None  # a cut the caller did not ask for
    cap = DEFAULT_MAX_EPISODE_STEPS if warn else max_episode_steps
    for what in ("observation", "action"):
        _check_plays(agent, what, getattr(agent, f"{what}_space", None), getattr(env, f"{what}_space"))
    if getattr(agent, "env", None) is env and getattr(agent, "_obs", None) is not None:
        agent._obs = None  # the episode learn() was in is over: it starts a new one, as after a load
    own_stream = seed is not None and isinstance(getattr(agent, "predict_rng", None), np.random.Generator)
    kept = agent.predict_rng if own_stream else None
    if own_stream:
        agent.predict_rng = np.random.default_rng(seed)
    returns = []
    act = agent.predict
    by_name = _takes_deterministic(act)
    try:
        for i in range(n_episodes):
            obs, _ = env.reset(seed=None if seed is None else seed + i)
            total, done, steps = 0.0, False, 0
            while not done:
                action = act(obs, deterministic=deterministic) if by_name else act(obs, deterministic)
                if isinstance(action, tuple):
                    action = _action_of(action, env.action_space)
                obs, reward, terminated, truncated, _ = env.step(action)
                total, steps = total + float(reward), steps + 1
                done = terminated or truncated or steps == cap
            if warn and steps == cap and not (terminated or truncated):
                warn = False  # once per call
                warnings.warn(
                    f"evaluate: the env has no time limit, and episodes are cut at {cap} steps (one ran that"
                    " long): pass max_episode_steps= to cut elsewhere, or give the env a time limit"
                    " (gym.make(id, max_episode_steps=N); train.py: --set env.max_episode_steps=N)",
                    stacklevel=2,
                )
            returns.append(total)
    finally:
        if own_stream:
            agent.predict_rng = kept
    return returns


def time_limit(env: gym.Env) -> int | None:
    """The steps after which the env's TimeLimit (gym.make's for a registered limit) ends an episode, or None.
    An env's spec is no proof: `gym.make(id).unwrapped` keeps its spec and loses the limit."""
    return env.get_wrapper_attr("_max_episode_steps") if env.has_wrapper_attr("_max_episode_steps") else None


def _takes_deterministic(predict: Any) -> bool:
    """True when `predict` has a parameter named `deterministic` (ours, SB3's) or takes any keyword (a proxy
    forwarding to SB3's); else it goes second."""
    try:
        parameters = inspect.signature(predict).parameters.values()
    except (TypeError, ValueError):  # a builtin or an object whose signature cannot be read
        return False
    return any(p.name == "deterministic" or p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters)


def _action_of(returned: tuple, space: gym.Space) -> Any:
    """The action in what predict returned: SB3's `(action, state)` gives its first item, where the pair is
    no action of `space` itself (a Box(2,) action may come as a tuple of two numbers)."""
    if len(returned) != 2 or _holds(space, returned) or not _holds(space, returned[0]):
        return returned
    if returned[1] is not None:
        raise ValueError(
            "evaluate plays memoryless policies: this predict returned a recurrent state, which would be lost"
            " between steps (use Stable-Baselines3's evaluate_policy for a recurrent model)"
        )
    return returned[0]


def _holds(space: gym.Space, action: Any) -> bool:
    try:
        return bool(space.contains(action))
    except (TypeError, ValueError):  # a pair with None inside is no array of the space
        return False


def _check_plays(agent: Agent, what: str, mine: gym.Space | None, theirs: gym.Space) -> None:
    """Refuse an env the agent cannot play (a maze agent on FrozenLake: nonsense, or a failure mid-episode).

    Discrete spaces must be equal and Box shapes too; an env's action bounds may be wider than the agent's
    (a ClipAction env's are infinite), observation bounds may differ (a normalising wrapper's). Any object
    with `predict()` and no spaces plays, as with SB3's evaluate_policy.
    """
    if not isinstance(mine, gym.spaces.Discrete | gym.spaces.Box):
        return
    fits = type(mine) is type(theirs)
    if fits and isinstance(mine, gym.spaces.Discrete):
        fits = (mine.n, mine.start) == (theirs.n, theirs.start)
    elif fits:
        fits = mine.shape == theirs.shape
        if fits and what == "action":
            fits = bool(np.all(theirs.low <= mine.low) and np.all(mine.high <= theirs.high))
    if not fits:
        raise ValueError(f"{type(agent).__name__}'s {what} space {mine} does not fit the env's {theirs}")

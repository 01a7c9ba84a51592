"""Exact dynamic programming over a FrozenLake-style `env.unwrapped.P` table (any Discrete env with one)."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np


def _dense_model(env: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """`P` as padded arrays (S, A, K): probability, next state, reward, continue (1 unless terminated).

    Built once per call so that each sweep is a few numpy operations instead of a Python loop.
    """
    base = getattr(env, "unwrapped", env)
    n_states, n_actions = int(base.observation_space.n), int(base.action_space.n)
    table = base.P
    width = max(len(table[s][a]) for s in range(n_states) for a in range(n_actions))
    prob = np.zeros((n_states, n_actions, width))
    nxt = np.zeros((n_states, n_actions, width), dtype=np.int64)
    rew = np.zeros((n_states, n_actions, width))
    cont = np.zeros((n_states, n_actions, width))
    for s in range(n_states):
        for a in range(n_actions):
            for k, (p, s2, r, terminated) in enumerate(table[s][a]):
                prob[s, a, k], nxt[s, a, k], rew[s, a, k], cont[s, a, k] = p, s2, r, not terminated
    return prob, nxt, rew, cont


def _check_gamma(gamma: float) -> float:
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must be in [0, 1], got {gamma!r}")
    return float(gamma)


def solve(
    env: Any, gamma: float = 0.99, tol: float = 1e-10, max_iter: int = 100_000
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Value iteration: returns (V, Q, policy) with policy = argmax Q (first maximum on ties).

    Terminated outcomes do not bootstrap. Stops when no value moves by `tol` or more in a sweep;
    warns if `max_iter` sweeps were not enough (e.g. gamma=1 with no reachable terminal).
    """
    gamma = _check_gamma(gamma)
    prob, nxt, rew, cont = _dense_model(env)
    expected_reward = (prob * rew).sum(-1)
    weight = gamma * prob * cont
    sweep = lambda v: (expected_reward + (weight * v[nxt]).sum(-1)).max(axis=1)  # noqa: E731
    v = _fixed_point(sweep, prob.shape[0], tol, max_iter, "value iteration")
    q = expected_reward + (weight * v[nxt]).sum(-1)
    return v, q, np.argmax(q, axis=1).astype(np.int64)


def policy_evaluation(
    env: Any, policy: Any, gamma: float = 0.99, tol: float = 1e-10, max_iter: int = 100_000
) -> np.ndarray:
    """Expected discounted return V(s) of `policy` from every state, by iterative evaluation.

    `policy` is an action per state (shape (S,)) or action probabilities per state (shape (S, A)).
    """
    sweep = _policy_sweep(env, policy, _check_gamma(gamma))
    return _fixed_point(sweep, len(np.asarray(policy)), tol, max_iter, "policy evaluation")


def horizon_return(env: Any, policy: Any, horizon: int) -> np.ndarray:
    """Expected undiscounted return of `policy` from every state within `horizon` steps: what the mean of
    episodes cut by a time limit of `horizon` estimates (`horizon` backward sweeps from V = 0)."""
    sweep, v = _policy_sweep(env, policy, 1.0), np.zeros(len(np.asarray(policy)))
    for _ in range(int(horizon)):
        v = sweep(v)
    return v


def _policy_sweep(env: Any, policy: Any, gamma: float) -> Any:
    """The Bellman sweep of `policy`, an action per state (shape (S,)) or action probabilities (S, A)."""
    prob, nxt, rew, cont = _dense_model(env)
    n_states, n_actions = prob.shape[:2]
    pi = np.asarray(policy)
    if pi.shape == (n_states,):
        pi = np.eye(n_actions)[pi.astype(np.int64)]
    elif pi.shape != (n_states, n_actions):
        raise ValueError(f"policy must have shape ({n_states},) or ({n_states}, {n_actions}), got {pi.shape}")
    pi = pi[:, :, None]
    expected_reward = (pi * prob * rew).sum(axis=(1, 2))
    weight = gamma * pi * prob * cont
    return lambda v: expected_reward + (weight * v[nxt]).sum(axis=(1, 2))


def _fixed_point(sweep: Any, n_states: int, tol: float, max_iter: int, what: str) -> np.ndarray:
    """Apply a Bellman sweep from V = 0 until it moves V by less than `tol`; warn if it never does."""
    v = np.zeros(n_states)
    for _ in range(max_iter):
        v_new = sweep(v)
        delta = np.max(np.abs(v_new - v))
        v = v_new
        if delta < tol:
            return v
    warnings.warn(f"{what} did not converge within {max_iter} sweeps", RuntimeWarning, stacklevel=3)
    return v

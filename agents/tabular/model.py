"""The empirical model of tabular TD control's expected replay: each seen (s, a)'s outcomes, counted.

Dyna-Q's planning (Sutton & Barto 8.2) draws a previously seen (s, a) at random and updates it from a model
of the env. A model that keeps every outcome of (s, a) with its count is the maximum-likelihood estimate of
P(.|s, a), and an expected update over it (S&B 8.5) has no sampling noise and needs no step size.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from agents import saving

MODEL_FILE = "model.npz"


class EmpiricalModel:
    """For each seen pair p = s * n_actions + a: (s', terminated) -> [count, sum of rewards].

    Pairs are kept in the order first seen, so uniform draws over them, a save and a load are all
    deterministic; a pair's outcomes too (dicts keep insertion order), so sums add up alike after a load.
    """

    def __init__(self, n_actions: int) -> None:
        self.n_actions = n_actions
        self.pairs: list[int] = []
        """Seen pairs, first seen first: what planning draws from."""
        self.outcomes: dict[int, dict[int, list[float]]] = {}
        """pair -> {2 * s' + terminated: [count, reward sum]}."""

    def __len__(self) -> int:
        return len(self.pairs)

    def add(self, s: int, a: int, reward: float, s2: int, terminated: bool) -> None:
        pair = s * self.n_actions + a
        seen = self.outcomes.get(pair)
        if seen is None:
            seen = self.outcomes[pair] = {}
            self.pairs.append(pair)
        entry = seen.get(2 * s2 + int(terminated))
        if entry is None:
            seen[2 * s2 + int(terminated)] = [1, float(reward)]
        else:
            entry[0] += 1
            entry[1] += float(reward)

    def expected_target(self, pair: int, gamma: float, next_value: Callable[[int], float]) -> float:
        """The mean over the pair's counted outcomes of r + gamma next_value(s') (r alone on termination):
        an expected update's target (S&B 8.5), whatever the learner's value of s'."""
        total, value = 0, 0.0
        for key, (n, reward_sum) in self.outcomes[pair].items():
            s2, terminated = divmod(key, 2)
            value += reward_sum if terminated else reward_sum + n * gamma * next_value(s2)
            total += n
        return value / total

    def optimistic_target(
        self, pair: int, gamma: float, next_value: Callable[[int], float], optimism: float
    ) -> float:
        """The pair's target in the most hopeful model near the counts (MBIE, Strehl & Littman 2008): its
        best outcome takes min(1, optimism / sqrt(n)) / 2 of the probability mass from its worst ones.

        Few tries, wide doubt: a pair that slipped into a mine on 2 of its 4 tries (true chance 5 %) is
        worth trying again, where its mean says never (bench/tabular_study.md, round 10)."""
        scored, total = [], 0
        for key, (n, reward_sum) in self.outcomes[pair].items():
            s2, terminated = divmod(key, 2)
            scored.append((reward_sum / n + (0.0 if terminated else gamma * next_value(s2)), n))
            total += n
        if len(scored) == 1:
            return scored[0][0]
        scored.sort()
        best, n_best = scored[-1]
        to_move = min(1.0, optimism / math.sqrt(total)) / 2 * total  # in counts, at most the others' own
        value = 0.0
        for v, n in scored[:-1]:  # the worst outcomes give up their mass first
            moved = min(n, to_move)
            to_move -= moved
            value += (n - moved) * v + moved * best
        return (value + n_best * best) / total

    def draw(self, count: int, rng: np.random.Generator) -> list[int]:
        """`count` seen pairs, uniformly with replacement, from the caller's stream."""
        return [self.pairs[i] for i in rng.integers(len(self.pairs), size=count).tolist()]

    def state(self) -> dict[str, np.ndarray]:
        """One row per (pair, outcome), pairs in first-seen order: all that `set_state` needs."""
        rows = [(p, key, n, r) for p in self.pairs for key, (n, r) in self.outcomes[p].items()]
        pair, key, count, reward_sum = zip(*rows, strict=True) if rows else ((), (), (), ())
        return {
            "pair": np.asarray(pair, np.int64),
            "outcome": np.asarray(key, np.int64),
            "count": np.asarray(count, np.int64),
            "reward_sum": np.asarray(reward_sum, np.float64),
        }

    def set_state(self, state: dict[str, np.ndarray], n_states: int) -> None:
        """Rebuild from `state()`'s arrays, checked first: ValueError naming the problem, self unchanged."""
        missing = [k for k in ("pair", "outcome", "count", "reward_sum") if k not in state]
        if missing:
            raise ValueError(f"model.npz lacks the array {missing[0]!r}")
        pair, key, count, reward_sum = (state[k] for k in ("pair", "outcome", "count", "reward_sum"))
        if not len(pair) == len(key) == len(count) == len(reward_sum):
            raise ValueError("model.npz: its arrays differ in length")
        inside = not len(pair) or (
            pair.min() >= 0
            and pair.max() < n_states * self.n_actions
            and key.min() >= 0
            and key.max() < 2 * n_states
        )
        if not inside:
            raise ValueError(
                f"model.npz: a pair or outcome lies outside {n_states} states x {self.n_actions} actions"
            )
        if len(count) and count.min() < 1:
            raise ValueError("model.npz: an outcome has a count below 1")
        pairs: list[int] = []
        outcomes: dict[int, dict[int, list[float]]] = {}
        for p, k, n, r in zip(pair.tolist(), key.tolist(), count.tolist(), reward_sum.tolist(), strict=True):
            if p not in outcomes:
                outcomes[p] = {}
                pairs.append(p)
            outcomes[p][k] = [n, r]
        self.pairs, self.outcomes = pairs, outcomes


def read_model(folder: Path, state: dict[str, Any]) -> None:
    """Put a save's model.npz arrays, if it has the file, into the state `_read_state` collects."""
    if (folder / MODEL_FILE).is_file():
        state[MODEL_FILE] = saving.load_npz(folder / MODEL_FILE)


def staged_model(state: dict[str, Any], n_states: int, n_actions: int, needed_by: str) -> EmpiricalModel:
    """The model a save's state holds (popped from it), rebuilt and checked, nothing installed yet."""
    saved = state.pop(MODEL_FILE, None)
    if saved is None:
        raise ValueError(f"{MODEL_FILE} is missing: the save has {needed_by} but not its {MODEL_FILE}")
    model = EmpiricalModel(n_actions)
    model.set_state(saved, n_states)
    return model

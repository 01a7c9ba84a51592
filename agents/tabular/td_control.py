"""Tabular TD control: one core, three targets (Sutton & Barto, sections 6.4-6.6).

Q(s,a) += alpha * (target - Q(s,a)), with the target r + gamma * X and
- Q-learning (off-policy):  X = max_a' Q(s', a')
- SARSA (on-policy):        X = Q(s', a'), a' the action the behaviour policy takes next
- Expected SARSA:           X = sum_a' pi(a'|s') Q(s', a') under the epsilon-greedy policy.
On termination X = 0; on truncation (time limit) the target still bootstraps from s'.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents import config as cfg
from agents.base import Agent, linear_schedule
from agents.tabular.common import Tables, visit_step_size


@dataclass
class TDConfig:
    learning_rate: float = 0.1
    """Step size alpha of the TD update (of an entry's first update, when learning_rate_decay > 0)."""
    learning_rate_decay: float = 0.0
    """omega: the n-th update of Q(s,a) steps learning_rate / n**omega, averaging slip noise; 0: constant."""
    learning_rate_decay_start: int = 0
    """Updates of an entry at the full learning_rate before the decay begins (see `visit_step_size`)."""
    gamma: float = 0.99
    """Discount factor."""
    initial_value: float = 0.0
    """Q(s,a) before its first update; above every return it is optimism: the greedy tries the untried."""
    epsilon_start: float = 1.0
    """Exploration rate at step 0."""
    epsilon_end: float = 0.05
    """Exploration rate once the decay is over."""
    epsilon_decay_steps: int = 10_000
    """Env steps of the linear decay; 0 keeps epsilon_start throughout (unless epsilon_decay_per_state)."""
    epsilon_decay_per_state: float = 0.0
    """The decay lasts max(epsilon_decay_steps, this x n_states) steps: longer in bigger state spaces."""

    def check(self) -> None:
        cfg.positive("TDConfig", learning_rate=self.learning_rate)
        cfg.in_unit_interval(
            "TDConfig",
            gamma=self.gamma,
            epsilon_start=self.epsilon_start,
            epsilon_end=self.epsilon_end,
            learning_rate_decay=self.learning_rate_decay,
        )
        cfg.non_negative(
            "TDConfig",
            epsilon_decay_per_state=self.epsilon_decay_per_state,
            learning_rate_decay_start=self.learning_rate_decay_start,
        )
        if self.epsilon_decay_steps < 0:
            raise ValueError(f"epsilon_decay_steps must be >= 0, got {self.epsilon_decay_steps}")


class TDControl(Tables, Agent):
    """Epsilon-greedy TD control over a Q-table; subclasses choose the bootstrap target."""

    Config = TDConfig
    tables = ("q_table", "visits")
    optional_tables = ("visits",)  # saves before visit counts ran with a constant step size
    on_policy = False
    """True when the next action must be chosen before the update (SARSA)."""

    def _setup(self) -> None:
        self.q_table = np.full((self.n_states, self.n_actions), self.config.initial_value)
        self.visits = np.zeros((self.n_states, self.n_actions), np.int64)
        """Updates of each Q(s,a) so far: the n of its step size."""
        self._obs: int | None = None
        self._next_action: int | None = None
        c = self.config
        self.epsilon_decay = max(c.epsilon_decay_steps, round(c.epsilon_decay_per_state * self.n_states))
        """The length of the linear epsilon decay in env steps, for this state space."""

    @property
    def epsilon(self) -> float:
        c = self.config
        return linear_schedule(c.epsilon_start, c.epsilon_end, self.epsilon_decay, self.num_timesteps)

    def _greedy(self, row: list[float], rng: np.random.Generator) -> int:
        """Argmax with ties broken at random: a zero-initialised table must not favour action 0."""
        best = max(row)
        ties = [a for a, q in enumerate(row) if q == best]
        return ties[0] if len(ties) == 1 else ties[int(rng.integers(len(ties)))]

    def _behaviour(self, s: int) -> int:
        if self.rng.random() < self.epsilon:
            return int(self.rng.integers(self.n_actions))
        return self._greedy(self.q_table[s].tolist(), self.rng)

    def _bootstrap(self, s2: int, a2: int | None) -> float:
        raise NotImplementedError

    def _step(self) -> list[tuple[float, int]]:
        if self._obs is None:
            self._obs = int(self._reset_env()) - self.observation_space.start
            self._next_action = None
        s = self._obs
        a = self._next_action if self._next_action is not None else self._behaviour(s)
        obs, reward, terminated, truncated = self._step_env(a + self.action_space.start)
        s2 = int(obs) - self.observation_space.start
        a2 = self._behaviour(s2) if self.on_policy and not terminated else None
        c = self.config
        target = reward if terminated else reward + c.gamma * self._bootstrap(s2, a2)
        row, visits = self.q_table[s], self.visits[s]  # views: one numpy index each on this hot path
        n = int(visits[a]) + 1  # a Python int: numpy scalar arithmetic costs microseconds a step
        visits[a] = n
        alpha = visit_step_size(c.learning_rate, n, c.learning_rate_decay, c.learning_rate_decay_start)
        row[a] += alpha * (target - row[a])
        self._obs, self._next_action = s2, a2
        if terminated or truncated:
            self._obs = None
            return self._finished_episode()
        return []

    def _act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        states = obs - self.observation_space.start
        if deterministic:
            return np.argmax(self.q_table[states], axis=1) + self.action_space.start
        eps = self.epsilon
        rng = self.predict_rng
        actions = [
            int(rng.integers(self.n_actions))
            if rng.random() < eps
            else self._greedy(self.q_table[s].tolist(), rng)
            for s in states
        ]
        return np.asarray(actions, np.int64) + self.action_space.start


class QLearning(TDControl):
    """Off-policy TD control: learns the greedy policy's values while acting epsilon-greedily."""

    def _bootstrap(self, s2: int, a2: int | None) -> float:
        return max(self.q_table[s2].tolist())  # faster than ndarray.max() on a handful of actions


class Sarsa(TDControl):
    """On-policy TD control: learns the values of the epsilon-greedy policy it follows."""

    on_policy = True

    def _bootstrap(self, s2: int, a2: int | None) -> float:
        return float(self.q_table[s2][a2])


class ExpectedSarsa(TDControl):
    """SARSA with the expectation over the next action in place of a sample of it."""

    def _bootstrap(self, s2: int, a2: int | None) -> float:
        return expected_value(self.q_table[s2], self.epsilon)


def expected_value(q_row: np.ndarray, epsilon: float) -> float:
    """E[Q(s', A)] under epsilon-greedy, the greedy mass split evenly among tied maxima."""
    n = q_row.shape[0]
    best = q_row == q_row.max()
    probs = np.full(n, epsilon / n)
    probs[best] += (1.0 - epsilon) / best.sum()
    return float(probs @ q_row)

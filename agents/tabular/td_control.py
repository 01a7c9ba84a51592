"""Tabular TD control: one core, three targets (Sutton & Barto, sections 6.4-6.6).

Q(s,a) += alpha * (target - Q(s,a)), with the target r + gamma * X and
- Q-learning (off-policy):  X = max_a' Q(s', a')
- SARSA (on-policy):        X = Q(s', a'), a' the action the behaviour policy takes next
- Expected SARSA:           X = sum_a' pi(a'|s') Q(s', a') under the epsilon-greedy policy.
On termination X = 0; on truncation (time limit) the target still bootstraps from s'.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents import config as cfg
from agents import saving
from agents.base import Agent
from agents.config import linear_schedule, per_state_length
from agents.replay import ReplayBuffer
from agents.tabular.common import Tables, visit_step_size
from agents.tabular.model import MODEL_FILE, EmpiricalModel, read_model, staged_model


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
    replay_updates: int = 0
    """After each env step, this many past transitions, drawn uniformly from the replay buffer, are updated
    again (experience replay; Dyna-Q's planning with the sample model), or with replay_expected this many
    seen pairs from the empirical model: more from each env step where slip makes the targets noisy.
    SARSA draws a replayed target's next action from its policy of the moment; 0: none. The buffer keeps
    rewards in float32, exact for the maze's integer rewards."""
    replay_stochastic_only: bool = False
    """With replay_updates: replay only once some (s, a) has led to two different next states. A
    deterministic env then pays nothing for replay: its targets carry no sampling noise to average, and the
    Q-learning preset reaches its optimum without (bench/tabular_study.md). The SARSA and Expected SARSA
    presets replay in every env: their epsilon decays to 0, and replay recomputes the greedy targets
    (rounds 9 and 10).
    Buffer or model fill from the first step."""
    replay_buffer_size: int = 200_000
    """Transitions the replay buffer holds (agents.replay.ReplayBuffer); the oldest are overwritten."""
    replay_expected: bool = False
    """With replay_updates: each replayed update draws a seen (s, a) uniformly (Dyna-Q) and sets Q(s, a) to
    its target's expectation over every outcome stored for it (`EmpiricalModel`, S&B 8.5's expected
    update), in place of one stored transition's sample update. No sampling noise and no step size: a
    sample update's decaying alpha cannot both average slip noise and forget the early, wrong bootstraps
    (bench/tabular_study.md, round 8). Keeps counts, not transitions: no buffer."""
    model_optimism: float = 0.0
    """c > 0, with replay_expected: directed exploration (MBIE). Once replay runs the behaviour is greedy on
    a second table, `explore_table`, whose expected updates give each pair's best outcome min(1, c/sqrt(n))/2
    of the mass of its worst (`EmpiricalModel.optimistic_target`), capped below initial_value so untried
    pairs still come first. A rare bad outcome met early (a 5 % mine on 2 of 4 tries) no longer ends a
    pair's tries for good. predict and the targets keep the plain table. 0: off."""

    def check(self, name: str) -> None:
        """Raise ValueError naming the agent (`name`) and the first value out of range."""
        cfg.positive(name, learning_rate=self.learning_rate)
        cfg.in_unit_interval(
            name,
            gamma=self.gamma,
            epsilon_start=self.epsilon_start,
            epsilon_end=self.epsilon_end,
            learning_rate_decay=self.learning_rate_decay,
        )
        cfg.non_negative(
            name,
            epsilon_decay_per_state=self.epsilon_decay_per_state,
            learning_rate_decay_start=self.learning_rate_decay_start,
        )
        if self.epsilon_decay_steps < 0:
            raise ValueError(f"{name}: epsilon_decay_steps must be >= 0, got {self.epsilon_decay_steps}")
        cfg.non_negative(name, replay_updates=self.replay_updates)
        cfg.positive(name, replay_buffer_size=self.replay_buffer_size)
        cfg.non_negative(name, model_optimism=self.model_optimism)
        if self.model_optimism and not (self.replay_updates and self.replay_expected):
            raise ValueError(f"{name}: model_optimism needs replay_updates > 0 and replay_expected")


UNSEEN, SEVERAL = -1, -2
"""Markers of TDControl.outcomes beside a next state's index."""


class TDControl(Tables, Agent):
    """Epsilon-greedy TD control over a Q-table; subclasses choose the bootstrap target."""

    Config = TDConfig
    tables = ("q_table", "visits", "outcomes", "explore_table")
    optional_tables = ("visits", "outcomes", "explore_table")  # older saves: constant steps, no replay
    on_policy = False
    """True when the next action must be chosen before the update (SARSA)."""

    def _setup(self) -> None:
        self.q_table = np.full((self.n_states, self.n_actions), self.config.initial_value)
        self.visits = np.zeros((self.n_states, self.n_actions), np.int64)
        """Updates of each Q(s,a) so far: the n of its step size."""
        self._obs: int | None = None
        self._next_action: int | None = None
        c = self.config
        self.epsilon_decay = per_state_length(c.epsilon_decay_steps, c.epsilon_decay_per_state, self.n_states)
        """The length of the linear epsilon decay in env steps, for this state space."""
        sampled = c.replay_updates and not c.replay_expected
        self.replay_buffer = self._new_buffer() if sampled else None
        """The last replay_buffer_size transitions, when replay_updates > 0 and not replay_expected."""
        self.empirical_model = (
            EmpiricalModel(self.n_actions) if c.replay_updates and c.replay_expected else None
        )
        """Every seen (s, a)'s outcomes, counted, with replay_expected."""
        self.outcomes = np.full((self.n_states, self.n_actions), UNSEEN, np.int64)
        """With replay_stochastic_only: each (s, a)'s one next state so far, UNSEEN, or SEVERAL."""
        self._replaying = self._replay_started()
        """Cached `_replay_started()`, read every step."""
        self.explore_table = self.q_table.copy()
        """With model_optimism, once replaying, the hopeful values the behaviour is greedy on; else unread."""
        self._hopeful_cap = math.nextafter(self.config.initial_value, -math.inf)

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
        table = self.explore_table if self.config.model_optimism and self._replaying else self.q_table
        return self._greedy(table[s].tolist(), self.rng)

    def _bootstrap(self, s2: int, a2: int | None = None) -> float:
        raise NotImplementedError

    def _step(self) -> list[tuple[float, int]]:
        if self._obs is None:
            self._obs = int(self._reset_env() - self.observation_space.start)
            self._next_action = None
        s = self._obs
        a = self._next_action if self._next_action is not None else self._behaviour(s)
        obs, reward, terminated, truncated = self._step_env(a + self.action_space.start)
        s2 = int(obs - self.observation_space.start)  # a Python int: the model's keys, and faster
        a2 = self._behaviour(s2) if self.on_policy and not terminated else None
        memory = self.replay_buffer if self.empirical_model is None else self.empirical_model
        if memory is not None:
            memory.add(s, a, reward, s2, terminated)
        if self.empirical_model is not None and self._replaying:
            # the env step's own update is the model's too: a sample update left in the final table would
            # be the one noisy entry of an otherwise expected one
            self._expected_update(s * self.n_actions + a)
        else:
            self._update(s, a, reward, s2, terminated, a2)
        if memory is not None and (self._replaying or self._second_outcome(s, a, s2)):
            if not self._replaying:
                self.explore_table[:] = self.q_table  # the hopeful values start from the plain ones
            self._replaying = True
            self._replay(self.config.replay_updates)
        self._obs, self._next_action = s2, a2
        if terminated or truncated:
            self._obs = None
            return self._finished_episode()
        return []

    def _update(self, s: int, a: int, reward: float, s2: int, terminated: bool, a2: int | None) -> None:
        """Q(s,a) += alpha_n (target - Q(s,a)), alpha_n from the entry's update count n."""
        c = self.config
        target = reward if terminated else reward + c.gamma * self._bootstrap(s2, a2)
        row, visits = self.q_table[s], self.visits[s]  # views: one numpy index each on this hot path
        n = int(visits[a]) + 1  # a Python int: numpy scalar arithmetic costs microseconds a step
        visits[a] = n
        alpha = visit_step_size(c.learning_rate, n, c.learning_rate_decay, c.learning_rate_decay_start)
        row[a] += alpha * (target - row[a])

    def _replay_started(self) -> bool:
        """Replay is on, and with replay_stochastic_only some (s, a) has already led to two next states."""
        c = self.config
        stochastic = bool((self.outcomes == SEVERAL).any())
        return bool(c.replay_updates) and (stochastic or not c.replay_stochastic_only)

    def _second_outcome(self, s: int, a: int, s2: int) -> bool:
        """Record s2 as an outcome of (s, a); True when (s, a) has now led to two different next states.

        Called only until the first True, so no entry is SEVERAL yet."""
        seen = int(self.outcomes[s, a])
        if seen == UNSEEN:
            self.outcomes[s, a] = s2
            return False
        if seen == s2:
            return False
        self.outcomes[s, a] = SEVERAL
        return True

    def _replay(self, count: int) -> None:
        """With replay_expected, `count` seen pairs, each set to its expected target (not counted as visits:
        there is no step size); otherwise `count` stored transitions' sample updates."""
        if self.empirical_model is None:
            return self._replay_sampled(count)
        for pair in self.empirical_model.draw(count, self.rng):
            self._expected_update(pair)

    def _expected_update(self, pair: int) -> None:
        """Q(s, a) = the mean over the stored outcomes of r + gamma * X(s'), pair = s * n_actions + a."""
        s, a = divmod(pair, self.n_actions)
        model, gamma = self.empirical_model, self.config.gamma
        self.q_table[s, a] = model.expected_target(pair, gamma, self._bootstrap)  # a2 None: a replayed target
        if self.config.model_optimism:
            hopeful = model.optimistic_target(pair, gamma, self._hopeful_max, self.config.model_optimism)
            self.explore_table[s, a] = min(hopeful, self._hopeful_cap)

    def _hopeful_max(self, s2: int) -> float:
        return max(self.explore_table[s2].tolist())

    def _replay_sampled(self, count: int) -> None:
        """`count` stored transitions, drawn uniformly with replacement, updated again against today's Q.

        A stored (s, a, r, s') is a sample of the env's P(.|s, a) whenever it was taken, so an off-policy
        target may use it again; its update counts as a visit, so the step sizes keep averaging. One at a
        time, as the env step's own update: a batch would add up the steps of repeated entries.
        """
        batch = self.replay_buffer.gather(self.replay_buffer.sample_indices((count,), self.rng))
        for s, a, reward, s2, terminated in zip(*(field.tolist() for field in batch), strict=True):
            self._update(s, a, reward, s2, terminated > 0, None)

    # ---- saving: the replay buffer (or the empirical model) beside the tables ---------------------
    def _save(self, folder: Path) -> None:
        super()._save(folder)
        if self.replay_buffer is not None:
            np.savez(folder / "replay.npz", **self.replay_buffer.state())
        if self.empirical_model is not None:
            np.savez(folder / MODEL_FILE, **self.empirical_model.state())

    @classmethod
    def _read_state(cls, folder: Path) -> dict[str, Any]:
        state = super()._read_state(folder)
        if (folder / "replay.npz").is_file():
            state["replay.npz"] = saving.load_npz(folder / "replay.npz")
        read_model(folder, state)
        return state

    def _set_state(self, state: dict[str, Any]) -> None:
        """The tables, and with replay_updates the buffer or model (checked before anything is installed)."""
        saved_buffer = state.pop("replay.npz", None)
        staged: EmpiricalModel | ReplayBuffer | None = None
        if self.empirical_model is not None:
            staged = staged_model(state, self.n_states, self.n_actions, "replay_updates")
        elif self.replay_buffer is not None:
            if saved_buffer is None:
                raise ValueError("replay.npz is missing: the save has replay_updates but not its replay.npz")
            staged = self._new_buffer()
            staged.set_state(saved_buffer)
        state.pop(MODEL_FILE, None)
        older = "explore_table" not in state
        super()._set_state(state)
        if older:  # a save from before model_optimism: its hopeful values start from its plain ones
            self.explore_table = self.q_table.copy()
        if self.empirical_model is not None:
            self.empirical_model = staged
        elif self.replay_buffer is not None:
            self.replay_buffer = staged
        self._replaying = self._replay_started()

    def _new_buffer(self) -> ReplayBuffer:
        return ReplayBuffer(self.config.replay_buffer_size, (), np.int64, (), np.int64)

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

    def _bootstrap(self, s2: int, a2: int | None = None) -> float:
        return max(self.q_table[s2].tolist())  # faster than ndarray.max() on a handful of actions


class Sarsa(TDControl):
    """On-policy TD control: learns the values of the epsilon-greedy policy it follows."""

    on_policy = True

    def _bootstrap(self, s2: int, a2: int | None = None) -> float:
        """Q(s', a'); a replayed update (a2 None) draws a' from today's policy: a stored transition is a
        sample of the env whichever policy took it, but its next action was the old policy's."""
        if a2 is None:
            # A greedy draw on this table is worth its max, whichever tie it picks: skip the draw (report maps
            # 1000-1002, slip 0.1: 30 CPU s, 53 with). Not when the behaviour is greedy on the hopeful table.
            hopeful = self.config.model_optimism and self._replaying
            if self.epsilon == 0.0 and not hopeful:
                return max(self.q_table[s2].tolist())
            a2 = self._behaviour(s2)
        return float(self.q_table[s2][a2])


class ExpectedSarsa(TDControl):
    """SARSA with the expectation over the next action in place of a sample of it."""

    def _bootstrap(self, s2: int, a2: int | None = None) -> float:
        return expected_value(self.q_table[s2].tolist(), self.epsilon)


def expected_value(q_row: list[float], epsilon: float) -> float:
    """E[Q(s', A)] under epsilon-greedy: epsilon * mean(Q) + (1 - epsilon) * max(Q).

    The greedy mass 1 - epsilon falls on the maxima, however many tie, so it is worth (1 - epsilon) max.
    On a Python list, not an ndarray: numpy's per-call overhead made Expected SARSA's expected replay 6x
    slower (tuning maps 0-1, slip 0.1: 109 s, now 19 s; bench/tabular_study.md, round 9).
    """
    best = max(q_row)
    return best if epsilon == 0.0 else (1.0 - epsilon) * best + epsilon * sum(q_row) / len(q_row)

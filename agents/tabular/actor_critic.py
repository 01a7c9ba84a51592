"""Tabular actor-critic (Sutton & Barto, 1st ed., section 6.6; traces as in section 7.7).

The actor is a Gibbs softmax over preferences p(s, a); the critic is a state-value table V(s). After
every action the critic computes the TD error delta = r + gamma V(s') - V(s) (V(s') = 0 on
termination), and that one scalar drives both:
    V(s)    += critic_learning_rate * delta    (times critic_positive_step if delta > 0, see below)
    p(s, a) += actor_learning_rate  * delta * c,   c = 1 ("plain") or 1 - pi(s, a) ("inverse"),
the inverse factor floored at inverse_credit_floor (0: the book's rule; the RobotMaze preset's 1/2, see
`inverse_credit` for why).
With trace_decay = lambda > 0 both updates are spread over eligibility traces instead. With
planning_updates > 0, once the env has slipped, both are driven by the expected TD error over an empirical
model of the counted outcomes instead, for the env step's pair and for that many seen pairs a step (Dyna,
S&B 8.2; `_expected_update`).
With temperature_start T0 > 1 the actor acts by softmax(p / T), T falling from T0 to 1 (`temperature`;
in no preset: at slip 0.1 level with the preset in round 14 of bench/tabular_study.md, below it in
round 15, with expected_td).

Why the RobotMaze preset starts the critic at 100 with a slow critic (0.03) and a faster actor (0.1):
while V(s) moves from V0 to V^pi(s), the TD errors at s sum to about (V^pi - V0) / alpha, and plain credit
gives all of them to the actions being taken, a drift of (beta / alpha)(V^pi - V0) in their preferences
whatever their advantages. From V0 = 0 it is positive: the first route to the goal is reinforced and
locked in (pi of the others ~ e^-20, never retried). From V0 = 100, above every return, it is negative:
each action taken is pushed down while the critic descends, so the others are tried in turn
(bench/tabular_study.md, round 4: report maps at slip 0, 91/120 -> 115/120 optimal with plain credit).
Twice both steps at the same ratio (round 15) converged faster at slip 0.1 but missed the slip-0 optimum
on two of 80 tuning maps with plain credit, so the slow pair stays.

Why the preset's critic also steps ten times further up than down (`critic_positive_step` 10): an on-policy
critic values the soft policy it follows, and a soft policy beside a mine scores far below its greedy route.
So V descends past the value the greedy route will have (tuning map 67, the start: to 84.8 against 90.2), then
climbs back as the policy sharpens, and the climb's positive TD errors, (beta / alpha) x 5.4 = +18 of
preference, all go to the action taken at that time. The better action (0.195 more), whose next state kept
its stale soft-policy value (84.0 against V* 90.3), was locked out for good. Stepping m times further on a
positive error makes V an upper expectile (tau = m / (1 + m)) of its TD target over the actor's choices,
near the best one's value rather than their average, so the critic neither undershoots nor climbs back
(round 5 of bench/tabular_study.md; report maps 1240-1479 at slip 0: 225/240 -> 240/240 optimal, plain
credit). Only on transitions never seen to slip (`_critic_factor`): on a random outcome the same step would
discount the env's risk instead (why the gate: round 5's tuning runs at slip 0.1).

Why `expected_td` (round 14): at slip 0.1 nearly every pair slips sooner or later, the gate then takes
the expectile away, and the critic sinks below the greedy route as round 4's did (tuning map 14, beside the
goal: V 55.4 against V* 77.5) while the climb back locks in the move taken: the greedy route loops. Averaged
over the pair's counted outcomes, the TD error no longer carries a slip's outcome, so the expectile can apply
to every pair and ranges over the actor's choices only (the same map: V 77.8, the goal reached).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np

from agents import config as cfg
from agents.base import Agent
from agents.config import linear_schedule, per_state_length
from agents.tabular.common import Tables, visit_step_size
from agents.tabular.model import MODEL_FILE, EmpiricalModel, read_model, staged_model


@dataclass
class TabularActorCriticConfig:
    actor_learning_rate: float = 0.1
    """Step size beta of the preference update (at a state's first visit, when the decay is > 0)."""
    critic_learning_rate: float = 0.1
    """Step size alpha of the value update (at a state's first visit, when the decay is > 0)."""
    actor_learning_rate_decay: float = 0.0
    """omega_actor: the n-th visit of s steps actor_learning_rate / n**omega_actor, to average slip noise."""
    critic_learning_rate_decay: float = 0.0
    """omega_critic: the n-th visit of s steps critic_learning_rate / n**omega_critic, for the same reason."""
    gamma: float = 0.99
    """Discount factor."""
    initial_value: float = 0.0
    """V(s) before its first update; above the returns it makes unvisited states look good (optimism)."""
    credit: Literal["plain", "inverse"] = "plain"
    """"plain": p += beta delta; "inverse": p += beta delta max(1 - pi(s,a), inverse_credit_floor)."""
    inverse_credit_floor: float = 0.0
    """The least credit of "inverse": 0 is S&B's 1 - pi; the RobotMaze preset's 0.5 (`inverse_credit`)."""
    trace_decay: float = 0.0
    """lambda of the eligibility traces of actor and critic; 0 is the one-step method."""
    critic_positive_step: float = 1.0
    """m: a positive TD error moves V(s) by critic_learning_rate * m * delta, where (s, a) never slipped."""
    planning_updates: int = 0
    """Dyna planning once some (s, a) has led to two next states (slip): after each env step this many
    seen pairs, drawn uniformly from an empirical model of the counted outcomes (`EmpiricalModel`), get an
    expected update (`_expected_update`), and so does the env step's own pair. 0: none; a deterministic
    env never starts it. Needs trace_decay 0."""
    expected_td: bool = False
    """True: the env step's TD error is its expectation over the pair's counted outcomes, Q_model(s, a) - V(s)
    (`EmpiricalModel`), once the pair has had two, so one slip's outcome does not move V or p by itself, and
    critic_positive_step applies to every pair (the env's risk is averaged by the model, not discounted by
    the expectile). Needs trace_decay 0."""
    temperature_start: float = 1.0
    """T0 of the Gibbs policy softmax(p / T) the actor acts by: T falls geometrically from T0 to 1 over
    max(temperature_decay_steps, temperature_decay_per_state x n_states) env steps, then stays 1. 1: none."""
    temperature_decay_steps: int = 0
    """Env steps of the temperature's fall (with temperature_decay_per_state, the longer of the two)."""
    temperature_decay_per_state: float = 0.0
    """The fall lasts at least this x n_states steps: longer in bigger state spaces, as epsilon's does."""

    def check(self, name: str) -> None:
        """Raise ValueError naming the agent (`name`) and the first value out of range."""
        cfg.positive(name, actor_learning_rate=self.actor_learning_rate)
        cfg.positive(name, critic_learning_rate=self.critic_learning_rate)
        cfg.positive(name, critic_positive_step=self.critic_positive_step)
        if self.trace_decay > 0 and self.critic_positive_step != 1.0:
            # traces add up to 1 / (1 - gamma lambda) steps at once: times m, the critic diverged in a test
            raise ValueError(
                f"{name}: critic_positive_step {self.critic_positive_step} needs trace_decay 0 "
                f"(got {self.trace_decay}); set critic_positive_step=1.0 to use traces"
            )
        cfg.non_negative(name, planning_updates=self.planning_updates)
        cfg.non_negative(
            name,
            temperature_decay_steps=self.temperature_decay_steps,
            temperature_decay_per_state=self.temperature_decay_per_state,
        )
        if self.temperature_start < 1.0:
            raise ValueError(f"{name}: temperature_start must be >= 1, got {self.temperature_start}")
        if self.planning_updates and self.trace_decay > 0:
            raise ValueError(f"{name}: planning_updates {self.planning_updates} needs trace_decay 0")
        if self.expected_td and self.trace_decay > 0:
            raise ValueError(f"{name}: expected_td needs trace_decay 0 (got {self.trace_decay})")
        cfg.in_unit_interval(
            name,
            gamma=self.gamma,
            trace_decay=self.trace_decay,
            actor_learning_rate_decay=self.actor_learning_rate_decay,
            critic_learning_rate_decay=self.critic_learning_rate_decay,
            inverse_credit_floor=self.inverse_credit_floor,
        )


def softmax(preferences: np.ndarray) -> np.ndarray:
    """Gibbs distribution over the last axis, shifted by the max so large preferences cannot overflow."""
    z = np.exp(preferences - preferences.max(axis=-1, keepdims=True))
    return z / z.sum(axis=-1, keepdims=True)


def draw(probs: np.ndarray, u: float) -> int:
    """The action whose cumulative probability first exceeds the uniform draw u (inverse CDF)."""
    return min(int(np.searchsorted(np.cumsum(probs), u, side="right")), len(probs) - 1)


def inverse_credit(prob: float, floor: float) -> float:
    """The "inverse" factor of the taken action's step: 1 - pi(s,a), but never below `floor`.

    Why the floor (the first version used 1 - pi alone): one large TD error (tens on this reward scale,
    times beta) can make an action all but certain in one step, and then 1 - pi ~ 0 scales every later
    negative delta away too. A policy that had settled into a loop of -1 steps (greedy return -100 at the
    time limit, -96/-98 after collecting powers: loops, not mines) could never unlearn it; its critic sank
    to the loop's own value -1 / (1 - gamma) = -100, where delta is 0 and the loop is a fixed point. The
    factor must not depend on the sign of delta either: damping only positive deltas (tried first) makes
    the update biased under noisy TD errors (slip), pulling every likely action down towards uniform.
    The preset's floor, 0.5, was chosen on tuning maps 0-19 (0.25 and 0.5 tried; bench/tabular_study.md).
    """
    return max(1.0 - prob, floor)


class TabularActorCritic(Tables, Agent):
    """Separate actor (preferences) and critic (values), both driven by the critic's TD error."""

    Config = TabularActorCriticConfig
    added_hyperparameters: ClassVar[dict[str, Any]] = {"inverse_credit_floor": 0.5}  # before 2026-12-25
    tables = ("preferences", "values", "visits", "next_states", "stochastic")
    optional_tables = ("visits", "next_states", "stochastic")  # saves from before these tables existed

    def _setup(self) -> None:
        self.preferences = np.zeros((self.n_states, self.n_actions))
        self.values = np.full(self.n_states, self.config.initial_value)
        self.visits = np.zeros(self.n_states, np.int64)
        """Updates made in each state so far: the n of its step sizes."""
        self.next_states = np.full((self.n_states, self.n_actions), -1, np.int64)
        """The next state each (s, a) last led to (-1: never taken); kept when critic_positive_step != 1."""
        self.stochastic = np.zeros((self.n_states, self.n_actions), bool)
        """True once (s, a) has led to two different next states (slip): its critic steps alpha both ways."""
        self._obs: int | None = None
        c = self.config
        uses_model = c.planning_updates or c.expected_td
        self.empirical_model = EmpiricalModel(self.n_actions) if uses_model else None
        """Every seen (s, a)'s outcomes, counted, with planning_updates or expected_td."""
        self.temperature_decay = per_state_length(
            c.temperature_decay_steps, c.temperature_decay_per_state, self.n_states
        )
        """Env steps of the temperature's fall."""
        self._planning = False
        """Planning has started: planning_updates and some (s, a) seen to slip (`stochastic`)."""
        if self.config.trace_decay > 0:
            self._actor_trace = np.zeros_like(self.preferences)
            self._critic_trace = np.zeros_like(self.values)

    def temperature(self) -> float:
        """T of the Gibbs policy at this step: T0 ** (1 - progress), so 1 once the fall is over."""
        c = self.config
        if c.temperature_start == 1.0:
            return 1.0
        log_t = linear_schedule(
            math.log(c.temperature_start), 0.0, self.temperature_decay, self.num_timesteps
        )
        return math.exp(log_t)

    def policy(self, s: int) -> np.ndarray:
        """pi(s, .): the actor's action probabilities in state s, softmax(p(s, .) / T)."""
        t, row = self.temperature(), self.preferences[s]
        # without a temperature, no array division: 18.7 against 21.2 us a call (timeit, beside two runs)
        return softmax(row if t == 1.0 else row / t)

    def _step(self) -> list[tuple[float, int]]:
        c = self.config
        if self._obs is None:
            self._obs = int(self._reset_env() - self.observation_space.start)
            if c.trace_decay > 0:
                self._actor_trace[:] = 0.0
                self._critic_trace[:] = 0.0
        s = self._obs
        pi = self.policy(s)
        a = draw(pi, self.rng.random())
        obs, reward, terminated, truncated = self._step_env(a + self.action_space.start)
        s2 = int(obs - self.observation_space.start)  # a Python int: the model's keys, and faster
        if self.empirical_model is not None:
            self.empirical_model.add(s, a, reward, s2, terminated)
        if self._planning:
            self.visits[s] += 1
            self._expected_update(s * self.n_actions + a)
            self._plan(c.planning_updates)
        else:
            self._sample_update(s, a, pi, reward, s2, terminated)
        self._obs = s2
        if terminated or truncated:
            self._obs = None
            return self._finished_episode()
        return []

    def _sample_update(
        self, s: int, a: int, pi: np.ndarray, reward: float, s2: int, terminated: bool
    ) -> None:
        """The one-step (or traced) update from the TD error of the transition just made."""
        c = self.config
        pair = s * self.n_actions + a
        if c.expected_td and len(self.empirical_model.outcomes[pair]) > 1:  # it counts this step's outcome
            delta = self._model_q(pair) - self.values[s]
        else:  # (a pair seen with one outcome: its sample error, the same number without the rounding)
            delta = reward + (0.0 if terminated else c.gamma * self.values[s2]) - self.values[s]
        credit = 1.0 if c.credit == "plain" else inverse_credit(pi[a], c.inverse_credit_floor)
        n = int(self.visits[s]) + 1  # a Python int: numpy scalar arithmetic costs microseconds a step
        self.visits[s] = n
        alpha = visit_step_size(c.critic_learning_rate, n, c.critic_learning_rate_decay)
        tracked = c.critic_positive_step != 1.0 or c.planning_updates  # both need to know what slipped
        up = self._critic_factor(s, a, s2, delta) if tracked else 1.0  # one-step only
        beta = visit_step_size(c.actor_learning_rate, n, c.actor_learning_rate_decay)
        if c.trace_decay > 0:
            decay = c.gamma * c.trace_decay
            self._critic_trace *= decay
            self._critic_trace[s] += alpha
            self._actor_trace *= decay
            self._actor_trace[s, a] += beta * credit
            self.values += delta * self._critic_trace
            self.preferences += delta * self._actor_trace
        else:
            self.values[s] += alpha * delta * up
            self.preferences[s, a] += beta * delta * credit
        if c.planning_updates and self.stochastic[s, a]:
            self._planning = True
            self._plan(c.planning_updates)

    def _plan(self, count: int) -> None:
        for pair in self.empirical_model.draw(count, self.rng):
            self._expected_update(pair)

    def _model_q(self, pair: int) -> float:
        """The model's Q(s, a): the mean over the pair's counted outcomes of r + gamma V(s')."""
        return self.empirical_model.expected_target(pair, self.config.gamma, self.values.item)  # a float

    def _expected_update(self, pair: int) -> None:
        """The expected TD error of the seen pair (s, a) drives both, as delta drives the sample update.

        Critic: V(s) = sum_b pi(b|s) Q(s, b) / sum_b pi(b|s) over the actions b seen in s, the model's value
        of the actor's policy, with no step size and no slip noise. Actor: p(s, a) += beta (Q(s, a) - V(s))
        credit. Each seen action is drawn in turn, so its own advantage moves it, not the TD errors of
        whichever action happened to be taken (which locked in routes: module docstring).
        """
        c, first = self.config, pair - pair % self.n_actions
        s, a = divmod(pair, self.n_actions)
        row = self.preferences[s].tolist()  # softmax on a list: numpy's per-call cost was 1/3 of planning's
        t = self.temperature()
        if t != 1.0:
            row = [p / t for p in row]
        top = max(row)
        weights = [math.exp(p - top) for p in row]
        total = sum(weights)
        pi = [w / total for w in weights]
        seen = self.empirical_model.outcomes
        q = {b: self._model_q(first + b) for b in range(self.n_actions) if first + b in seen}
        value = sum(pi[b] * v for b, v in q.items()) / sum(pi[b] for b in q)
        self.values[s] = value
        credit = 1.0 if c.credit == "plain" else inverse_credit(pi[a], c.inverse_credit_floor)
        n = max(int(self.visits[s]), 1)
        beta = visit_step_size(c.actor_learning_rate, n, c.actor_learning_rate_decay)
        self.preferences[s, a] += beta * (q[a] - value) * credit

    def _critic_factor(self, s: int, a: int, s2: int, delta: float) -> float:
        """critic_positive_step on a positive error of a pair never seen to slip (any: expected_td), else 1.

        The factor undoes the drag of the actor's own exploring on an on-policy critic (module docstring);
        on a transition whose outcome is random it would instead discount the env's risk (a 0.91-expectile
        all but ignores a 5 % mine outcome; applied everywhere it lost slip-0.1 tuning maps, round 5 of
        bench/tabular_study.md).
        """
        seen = int(self.next_states[s, a])
        if seen != s2:
            if seen >= 0:
                self.stochastic[s, a] = True
            self.next_states[s, a] = s2
        gated = self.stochastic[s, a] and not self.config.expected_td  # expected_td: the model averages slips
        return self.config.critic_positive_step if delta > 0 and not gated else 1.0

    # ---- saving: the empirical model beside the tables, with planning_updates or expected_td -------
    def _save(self, folder: Path) -> None:
        super()._save(folder)
        if self.empirical_model is not None:
            np.savez(folder / MODEL_FILE, **self.empirical_model.state())

    @classmethod
    def _read_state(cls, folder: Path) -> dict[str, Any]:
        state = super()._read_state(folder)
        read_model(folder, state)
        return state

    def _set_state(self, state: dict[str, Any]) -> None:
        """The tables, and the model if the agent keeps one (checked before anything is installed)."""
        model = None
        if self.empirical_model is not None:
            needed_by = "planning_updates" if self.config.planning_updates else "expected_td"
            model = staged_model(state, self.n_states, self.n_actions, needed_by)
        state.pop(MODEL_FILE, None)
        super()._set_state(state)
        if model is not None:
            self.empirical_model = model
            self._planning = bool(self.config.planning_updates and self.stochastic.any())

    def _act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        states = obs - self.observation_space.start
        if deterministic:
            return np.argmax(self.preferences[states], axis=1) + self.action_space.start
        actions = [draw(self.policy(s), self.predict_rng.random()) for s in states]
        return np.asarray(actions, np.int64) + self.action_space.start

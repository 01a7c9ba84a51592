"""Tabular actor-critic (Sutton & Barto, 1st ed., section 6.6; traces as in section 7.7).

The actor is a Gibbs softmax over preferences p(s, a); the critic is a state-value table V(s). After
every action the critic computes the TD error delta = r + gamma V(s') - V(s) (V(s') = 0 on
termination), and that one scalar drives both:
    V(s)    += critic_learning_rate * delta    (times critic_positive_step if delta > 0, see below)
    p(s, a) += actor_learning_rate  * delta * c,   c = 1 ("plain") or 1 - pi(s, a) ("inverse"),
the inverse factor floored at 1/2 (see `inverse_credit` for why).
With trace_decay = lambda > 0 both updates are spread over eligibility traces instead.

Why the RobotMaze preset starts the critic at 100 with a slow critic (0.03) and a faster actor (0.1):
while V(s) moves from V0 to V^pi(s), the TD errors at s sum to about (V^pi - V0) / alpha, and plain credit
gives all of them to the actions being taken, a drift of (beta / alpha)(V^pi - V0) in their preferences
whatever their advantages. From V0 = 0 it is positive: the first route to the goal is reinforced and
locked in (pi of the others ~ e^-20, never retried). From V0 = 100, above every return, it is negative:
each action taken is pushed down while the critic descends, so the others are tried in turn
(bench/tabular_study.md, round 4: report maps at slip 0, 91/120 -> 115/120 optimal with plain credit).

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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from agents import config as cfg
from agents.base import Agent
from agents.tabular.common import Tables, visit_step_size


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
    """"plain": p += beta delta; "inverse": p += beta delta max(1 - pi(s,a), 1/2) (`inverse_credit`)."""
    trace_decay: float = 0.0
    """lambda of the eligibility traces of actor and critic; 0 is the one-step method."""
    critic_positive_step: float = 1.0
    """m: a positive TD error moves V(s) by critic_learning_rate * m * delta, where (s, a) never slipped."""

    def check(self) -> None:
        name = "TabularActorCriticConfig"
        cfg.positive(name, actor_learning_rate=self.actor_learning_rate)
        cfg.positive(name, critic_learning_rate=self.critic_learning_rate)
        cfg.positive(name, critic_positive_step=self.critic_positive_step)
        if self.trace_decay > 0 and self.critic_positive_step != 1.0:
            # traces add up to 1 / (1 - gamma lambda) steps at once: times m, the critic diverged in a test
            raise ValueError(
                f"{name}: critic_positive_step {self.critic_positive_step} needs trace_decay 0 "
                f"(got {self.trace_decay}); set critic_positive_step=1.0 to use traces"
            )
        cfg.in_unit_interval(
            name,
            gamma=self.gamma,
            trace_decay=self.trace_decay,
            actor_learning_rate_decay=self.actor_learning_rate_decay,
            critic_learning_rate_decay=self.critic_learning_rate_decay,
        )


def softmax(preferences: np.ndarray) -> np.ndarray:
    """Gibbs distribution over the last axis, shifted by the max so large preferences cannot overflow."""
    z = np.exp(preferences - preferences.max(axis=-1, keepdims=True))
    return z / z.sum(axis=-1, keepdims=True)


def draw(probs: np.ndarray, u: float) -> int:
    """The action whose cumulative probability first exceeds the uniform draw u (inverse CDF)."""
    return min(int(np.searchsorted(np.cumsum(probs), u, side="right")), len(probs) - 1)


INVERSE_CREDIT_FLOOR = 0.5
"""The least credit of the "inverse" rule (tuning maps 0-19: 0.25 and 0.5 tried, 0.5 kept)."""


def inverse_credit(prob: float) -> float:
    """The "inverse" factor of the taken action's step: 1 - pi(s,a), but never below INVERSE_CREDIT_FLOOR.

    Why the floor (the first version used 1 - pi alone): one large TD error (tens on this reward scale,
    times beta) can make an action all but certain in one step, and then 1 - pi ~ 0 scales every later
    negative delta away too. A policy that had settled into a loop of -1 steps (greedy return -100 at the
    time limit, -96/-98 after collecting powers: loops, not mines) could never unlearn it; its critic sank
    to the loop's own value -1 / (1 - gamma) = -100, where delta is 0 and the loop is a fixed point. The
    factor must not depend on the sign of delta either: damping only positive deltas (tried first) makes
    the update biased under noisy TD errors (slip), pulling every likely action down towards uniform.
    """
    return max(1.0 - prob, INVERSE_CREDIT_FLOOR)


class TabularActorCritic(Tables, Agent):
    """Separate actor (preferences) and critic (values), both driven by the critic's TD error."""

    Config = TabularActorCriticConfig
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
        if self.config.trace_decay > 0:
            self._actor_trace = np.zeros_like(self.preferences)
            self._critic_trace = np.zeros_like(self.values)

    def policy(self, s: int) -> np.ndarray:
        """pi(s, .): the actor's action probabilities in state s."""
        return softmax(self.preferences[s])

    def _step(self) -> list[tuple[float, int]]:
        c = self.config
        if self._obs is None:
            self._obs = int(self._reset_env()) - self.observation_space.start
            if c.trace_decay > 0:
                self._actor_trace[:] = 0.0
                self._critic_trace[:] = 0.0
        s = self._obs
        pi = self.policy(s)
        a = draw(pi, self.rng.random())
        obs, reward, terminated, truncated = self._step_env(a + self.action_space.start)
        s2 = int(obs) - self.observation_space.start
        delta = reward + (0.0 if terminated else c.gamma * self.values[s2]) - self.values[s]
        credit = 1.0 if c.credit == "plain" else inverse_credit(pi[a])
        n = int(self.visits[s]) + 1  # a Python int: numpy scalar arithmetic costs microseconds a step
        self.visits[s] = n
        alpha = visit_step_size(c.critic_learning_rate, n, c.critic_learning_rate_decay)
        up = self._critic_factor(s, a, s2, delta) if c.critic_positive_step != 1.0 else 1.0  # one-step only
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
        self._obs = s2
        if terminated or truncated:
            self._obs = None
            return self._finished_episode()
        return []

    def _critic_factor(self, s: int, a: int, s2: int, delta: float) -> float:
        """critic_positive_step for a positive error of a transition never seen to slip, else 1.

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
        return self.config.critic_positive_step if delta > 0 and not self.stochastic[s, a] else 1.0

    def _act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        states = obs - self.observation_space.start
        if deterministic:
            return np.argmax(self.preferences[states], axis=1) + self.action_space.start
        actions = [draw(self.policy(s), self.predict_rng.random()) for s in states]
        return np.asarray(actions, np.int64) + self.action_space.start

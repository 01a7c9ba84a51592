"""Several envs stepped together, and the fixed-size rollout an on-policy update learns from.

gymnasium 1.x vector envs reset a finished env on their own, by default on the NEXT step (that step
ignores its action). We make every vector env with the same-step autoreset instead: the step that ends an
episode returns the first observation of the next one, and the true final observation in
info["final_obs"]. Each stored transition therefore carries the observation the env really reached as its
s', so no transition crosses an episode boundary and a truncated episode bootstraps from its true end
(copied before that reset, for envs that update one observation array in place).
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode


@dataclass
class VectorStep:
    """What one step of every env gave."""

    next_obs: np.ndarray
    """s' of each transition: the final observation where an episode ended."""
    rewards: np.ndarray
    terminated: np.ndarray
    done: np.ndarray
    """terminated or truncated: the episode ended (and the env has already started the next one)."""
    finished: list[tuple[float, int]]
    """(return, length) of the episodes that ended in this step, in env order."""


def make_vector_env(env: gym.Env, n_envs: int) -> gym.vector.VectorEnv:
    """`n_envs` copies of `env` with same-step autoreset.

    Deep copies, so each copy is the env passed in: its wrappers with their state (NormalizeObservation's
    statistics, say), its keyword arguments (a RobotMaze map) and any attribute set on it. An env that
    refuses a deep copy is remade from its spec instead (id, keyword arguments, recorded wrappers), and so
    is one that renders to a window, first, without the window (n_envs copies would open n_envs of them).
    """
    window = getattr(env, "render_mode", None) == "human"
    errors = []
    for make in (_remade, _copied) if window else (_copied, _remade):
        try:
            return make(env, n_envs, window)
        except Exception as error:  # whatever the env refuses: the other way, or say both
            errors.append(f"{type(error).__name__}: {error}")
    raise ValueError(
        f"{n_envs} copies of {env} are needed and it can be neither deep-copied nor remade from its spec "
        f"({'; '.join(errors)}); pass an env id, or wrappers that inherit "
        "gymnasium.utils.RecordConstructorArgs"
    )


class FinalObsCopy(gym.Wrapper):
    """The observation of a step that ends an episode, copied: the vector env keeps it as info["final_obs"]
    and then resets the env, and an env that returns its state array, updated in place, would set that
    same array to the first observation of the next episode (a truncation then bootstrapped from it)."""

    def step(self, action: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated or truncated:
            obs = copy.deepcopy(obs)
        return obs, reward, terminated, truncated, info


def _copied(env: gym.Env, n_envs: int, window: bool) -> gym.vector.VectorEnv:
    copies = [FinalObsCopy(copy.deepcopy(env)) for _ in range(n_envs)]
    return gym.vector.SyncVectorEnv([lambda e=e: e for e in copies], autoreset_mode=AutoresetMode.SAME_STEP)


def _remade(env: gym.Env, n_envs: int, window: bool) -> gym.vector.VectorEnv:
    spec = getattr(env, "spec", None)
    if spec is None or spec.entry_point is None:
        raise ValueError("it has no spec")
    if any(w.kwargs is None for w in spec.additional_wrappers):  # gym.make cannot remake such a wrapper
        raise ValueError("a wrapper does not record its arguments (gymnasium.utils.RecordConstructorArgs)")
    kwargs = {k: v for k, v in spec.kwargs.items() if not (window and k == "render_mode")}
    mode = {"autoreset_mode": AutoresetMode.SAME_STEP}
    spec = dataclasses.replace(spec, kwargs=kwargs)
    return gym.make_vec(spec, n_envs, "sync", vector_kwargs=mode, wrappers=[FinalObsCopy])


class VectorRunner:
    """The vector env and the episodes in progress; `obs` is None until the first reset."""

    def __init__(self, env: gym.Env, n_envs: int) -> None:
        self.env, self.n_envs = env, n_envs
        self.venv: gym.vector.VectorEnv | None = None
        self.obs: np.ndarray | None = None
        space = env.observation_space  # a Discrete index out of range: a one-hot of the wrong row, or none
        self.indices = (
            (space.start, space.start + space.n) if isinstance(space, gym.spaces.Discrete) else None
        )

    def _check_indices(self, obs: np.ndarray) -> None:
        """Raise on an index out of the Discrete space."""
        if self.indices is None:
            return
        values = obs.tolist()  # Python's min and max: 0.9 us for 4 envs, numpy's two reductions 3.4
        if min(values) < self.indices[0] or max(values) >= self.indices[1]:
            bad = next(v for v in values if not self.indices[0] <= v < self.indices[1])
            raise ValueError(
                f"an env returned observation {bad}: not an index of {self.env.observation_space}"
            )

    def reset(self, seed: int) -> None:
        if self.venv is None:
            self.venv = make_vector_env(self.env, self.n_envs)
        obs, _ = self.venv.reset(seed=seed)
        self._check_indices(obs)
        self.obs = obs
        self.returns = np.zeros(self.n_envs)
        self.lengths = np.zeros(self.n_envs, np.int64)

    def step(self, actions: np.ndarray) -> VectorStep:
        try:
            return self._step(actions)
        except BaseException:  # an env raised or gave an index out of its space (and the user may learn on):
            self.obs = None  # the copies' state is not known, so each starts a new episode, none across it
            raise

    def _step(self, actions: np.ndarray) -> VectorStep:
        obs, rewards, terminated, truncated, info = self.venv.step(actions)
        rewards = np.asarray(rewards, np.float64)
        terminated = np.asarray(terminated, bool)
        done = terminated | np.asarray(truncated, bool)
        next_obs = obs
        finished = []
        self.returns += rewards
        self.lengths += 1
        if done.any():
            next_obs = obs.copy()
            for i in np.flatnonzero(done):
                next_obs[i] = info["final_obs"][i]
                finished.append((float(self.returns[i]), int(self.lengths[i])))
                self.returns[i], self.lengths[i] = 0.0, 0
        self._check_indices(next_obs)
        if next_obs is not obs:
            self._check_indices(obs)
        self.obs = obs
        return VectorStep(next_obs, rewards, terminated, done, finished)


class Rollout:
    """Preallocated arrays of n_steps x n_envs transitions; row `t` is the next to fill."""

    def __init__(self, n_steps: int, n_envs: int, observation_space: gym.Space, action_space: gym.Space):
        self.n_steps, self.n_envs = n_steps, n_envs
        discrete_obs = isinstance(observation_space, gym.spaces.Discrete)
        self.obs_shape = () if discrete_obs else tuple(observation_space.shape)
        self.obs_dtype = np.int64 if discrete_obs else np.float32
        if isinstance(action_space, gym.spaces.Discrete):
            self.action_shape, self.action_dtype = (), np.int64
        else:
            self.action_shape, self.action_dtype = tuple(action_space.shape), np.float32
        grid = (n_steps, n_envs)
        self.obs = np.zeros((*grid, *self.obs_shape), self.obs_dtype)
        self.next_obs = np.zeros_like(self.obs)
        self.actions = np.zeros(grid + self.action_shape, self.action_dtype)
        self.rewards = np.zeros(grid, np.float32)
        self.terminated = np.zeros(grid, np.float32)
        self.done = np.zeros(grid, np.float32)
        self.t = 0

    @property
    def full(self) -> bool:
        return self.t == self.n_steps

    def add(self, obs: np.ndarray, actions: np.ndarray, step: VectorStep, reward_scale: float) -> None:
        t = self.t
        self.obs[t] = obs
        self.next_obs[t] = step.next_obs
        self.actions[t] = actions
        self.rewards[t] = step.rewards * reward_scale
        self.terminated[t] = step.terminated
        self.done[t] = step.done
        self.t = t + 1

    def first_non_finite(self) -> tuple[str, int] | None:
        """("observation" or "reward", row) of the earliest non-finite number among the rows filled so far,
        else None. Checked once a rollout is full, not at every step (the speed of a step of 4 CartPoles).

        Row t of `rewards` and `next_obs` came from step t; `obs` only repeats them (or holds a reset's
        observation), so it is looked at last.
        """
        if self.t == 0:
            return None
        checks = [("reward", self.rewards)]
        if self.obs_dtype == np.float32:
            checks += [("observation", self.next_obs), ("observation", self.obs)]
        found = []
        for what, array in checks:
            rows = ~np.isfinite(array[: self.t].reshape(self.t, -1)).all(axis=1)
            if rows.any():
                found.append((int(np.argmax(rows)), what))
        if not found:
            return None
        row, what = min(found, key=lambda item: item[0])  # min keeps the first of equal rows
        return what, row

    def refuse_non_finite(self, num_timesteps: int) -> None:
        """Stop training at the earliest non-finite number of the rows so far, naming its env step."""
        bad = self.first_non_finite()
        if bad is not None:
            what, row = bad
            at = num_timesteps - (self.t - row) * self.n_envs
            raise FloatingPointError(f"non-finite {what} from the env at step {at}: training stopped")

"""Several envs stepped together, and the fixed-size rollout an on-policy update learns from.

gymnasium 1.x vector envs reset a finished env on their own. `SyncVectorEnv` is made with the same-step
autoreset: the step that ends an episode returns the first observation of the next one, and the true final
observation in info["final_obs"]. A native vector env (CartPole's) resets on the next step instead: its
done step returns the final observation, and the following step ignores the action and returns the reset
observation; that step is no transition, so it is masked out of learning and of the step count. Either way
each stored transition carries the observation the env really reached, so none crosses an episode boundary.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import tensorflow as tf
from gymnasium.vector import AutoresetMode


@dataclass
class VectorStep:
    next_obs: np.ndarray
    """s' of each transition: the final observation where an episode ended."""
    rewards: np.ndarray
    terminated: np.ndarray
    done: np.ndarray
    mask: np.ndarray
    """1 for a real transition, 0 for a native env's reset step."""
    n_real: int
    finished: list[tuple[float, int]]
    """(return, length) of the episodes that ended in this step, in env order."""


def make_vector_env(env: gym.Env, n_envs: int, vectorization: str) -> gym.vector.VectorEnv:
    """`n_envs` copies of `env`, made from its spec (id and kwargs, so e.g. a RobotMaze map carries over)."""
    spec = getattr(env, "spec", None)
    if spec is None or spec.entry_point is None:
        if vectorization == "native":
            raise ValueError("vectorization='native' needs an env made by gym.make with a vector entry point")
        copies = [copy.deepcopy(env) for _ in range(n_envs)]
        fns = [lambda e=e: e for e in copies]
        return gym.vector.SyncVectorEnv(fns, autoreset_mode=AutoresetMode.SAME_STEP)
    spec = dataclasses.replace(spec, kwargs={k: v for k, v in spec.kwargs.items() if k != "render_mode"})
    if vectorization == "native":
        if spec.vector_entry_point is None or spec.additional_wrappers:
            raise ValueError(f"vectorization='native': {spec.id} has no vector implementation of its own")
        return gym.make_vec(spec, n_envs, vectorization_mode="vector_entry_point")
    return gym.make_vec(
        spec, n_envs, vectorization_mode="sync", vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP}
    )


class VectorRunner:
    """The vector env and the episodes in progress; `obs` is None until the first reset."""

    def __init__(self, env: gym.Env, n_envs: int, vectorization: str) -> None:
        spec = getattr(env, "spec", None)
        if vectorization == "native" and (spec is None or spec.vector_entry_point is None):
            name = "this env" if spec is None else spec.id
            raise ValueError(f"vectorization='native': {name} has no vector implementation of its own")
        self.env, self.n_envs, self.vectorization = env, n_envs, vectorization
        self.venv: gym.vector.VectorEnv | None = None
        self.obs: np.ndarray | None = None

    def reset(self, seed: int) -> None:
        if self.venv is None:
            self.venv = make_vector_env(self.env, self.n_envs, self.vectorization)
            mode = self.venv.metadata.get("autoreset_mode")
            if mode not in (AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP):
                raise ValueError(f"the vector env's autoreset mode {mode} is not supported")
            self.same_step = mode == AutoresetMode.SAME_STEP
        self.obs, _ = self.venv.reset(seed=seed)
        self.returns = np.zeros(self.n_envs)
        self.lengths = np.zeros(self.n_envs, np.int64)
        self.prev_done = np.zeros(self.n_envs, bool)

    def step(self, actions: np.ndarray) -> VectorStep:
        obs, rewards, terminated, truncated, info = self.venv.step(actions)
        rewards = np.asarray(rewards, np.float64)
        terminated = np.asarray(terminated, bool)
        done = terminated | np.asarray(truncated, bool)
        next_obs = obs
        if self.same_step:
            mask = np.ones(self.n_envs, bool)
            if done.any():
                next_obs = obs.copy()
                for i in np.flatnonzero(done):
                    next_obs[i] = info["final_obs"][i]
            stored_terminated, stored_done = terminated, done
        else:
            mask = ~self.prev_done
            # A reset step never bootstraps or links to its neighbours; its weight is zero anyway.
            stored_terminated, stored_done = terminated | self.prev_done, done | self.prev_done
            self.prev_done = done
        self.obs = obs
        self.returns += rewards * mask
        self.lengths += mask
        finished = []
        for i in np.flatnonzero(done):
            finished.append((float(self.returns[i]), int(self.lengths[i])))
            self.returns[i], self.lengths[i] = 0.0, 0
        return VectorStep(next_obs, rewards, stored_terminated, stored_done, mask, int(mask.sum()), finished)


class Rollout:
    """Preallocated arrays of n_steps x n_envs transitions; row `t` is the next to fill."""

    def __init__(self, n_steps: int, n_envs: int, observation_space: gym.Space, action_space: gym.Space):
        self.n_steps, self.n_envs = n_steps, n_envs
        discrete_obs = isinstance(observation_space, gym.spaces.Discrete)
        self.obs_shape = () if discrete_obs else tuple(observation_space.shape)
        self.obs_dtype = np.int64 if discrete_obs else np.float32
        self.obs_dim = int(np.prod(self.obs_shape))
        if isinstance(action_space, gym.spaces.Discrete):
            self.action_shape, self.action_dtype = (), np.int64
        else:
            self.action_shape, self.action_dtype = tuple(action_space.shape), np.float32
        grid = (n_steps, n_envs)
        # Views into two packed arrays, so an update passes 4 tensors rather than 9: every argument of a
        # concrete function costs a conversion and a check per call (about 0.05 ms each here).
        self.obs_pair = np.zeros((2, *grid, *self.obs_shape), self.obs_dtype)
        self.obs, self.next_obs = self.obs_pair
        self.actions = np.zeros(grid + self.action_shape, self.action_dtype)
        self.flags = np.zeros((4, *grid), np.float32)
        self.rewards, self.terminated, self.done, self.mask = self.flags
        self.t = 0

    @property
    def full(self) -> bool:
        return self.t == self.n_steps

    def add(self, obs: np.ndarray, actions: np.ndarray, step: VectorStep, reward_scale: float) -> None:
        t = self.t
        self.obs[t] = obs
        self.next_obs[t] = step.next_obs
        self.actions[t] = actions
        self.rewards[t] = step.rewards * reward_scale * step.mask
        self.terminated[t] = step.terminated
        self.done[t] = step.done
        self.mask[t] = step.mask
        self.t = t + 1

    def first_non_finite(self) -> tuple[str, int] | None:
        """("observation" or "reward", row) of the earliest non-finite number the envs gave, else None.

        Row t of `rewards` and `next_obs` came from step t; `obs` only repeats them (or holds a reset's
        observation), so it is looked at last.
        """
        checks = [("reward", self.rewards)]
        if self.obs_dtype == np.float32:
            checks += [("observation", self.next_obs), ("observation", self.obs)]
        found = []
        for what, array in checks:
            rows = ~np.isfinite(array.reshape(self.n_steps, -1)).all(axis=1)
            if rows.any():
                found.append((int(np.argmax(rows)), what))
        if not found:
            return None
        row, what = min(found, key=lambda item: item[0])  # min keeps the first of equal rows
        return what, row

    def tensors(self) -> tuple[np.ndarray, ...]:
        """The update's inputs: (obs, next_obs) and actions flattened to n_steps * n_envs rows; the flags."""
        batch = self.n_steps * self.n_envs
        return (
            self.obs_pair.reshape((2, batch, *self.obs_shape)),
            self.actions.reshape((batch, *self.action_shape)),
            self.flags,
        )

    def signature(self) -> list[tf.TensorSpec]:
        """Fixed shapes and dtypes of `tensors()` and of the extras (obs statistics, lr scale): one trace."""
        batch = self.n_steps * self.n_envs
        return [
            tf.TensorSpec((2, batch, *self.obs_shape), tf.as_dtype(self.obs_dtype)),
            tf.TensorSpec((batch, *self.action_shape), tf.as_dtype(self.action_dtype)),
            tf.TensorSpec((4, self.n_steps, self.n_envs), tf.float32),  # rewards, terminated, done, mask
            tf.TensorSpec((2 * self.obs_dim + 1,), tf.float32),  # obs mean, obs variance, lr scale
        ]


def merge_moments(stats: np.ndarray, x: np.ndarray) -> None:
    """Merge a batch into running (count, mean, variance), rows of `stats`, in place (Chan et al.)."""
    n = len(x)
    if n == 0:
        return
    x = x.astype(np.float64)
    count, mean, var = stats[0, 0], stats[1], stats[2]
    batch_mean, batch_var = x.mean(0), x.var(0)
    total = count + n
    delta = batch_mean - mean
    m2 = var * count + batch_var * n + np.square(delta) * count * n / total
    stats[1] = mean + delta * n / total
    stats[2] = m2 / total
    stats[0] = total

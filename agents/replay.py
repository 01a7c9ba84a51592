"""Experience replay: a preallocated numpy ring buffer, cheap to fill one transition at a time.

Numpy only, shared by the deep off-policy agents (DQN, DDPG, TD3) and tabular TD control's replay_updates.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Batch(NamedTuple):
    """Transitions drawn from the buffer, each field shaped (*indices.shape, ...)."""

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray


FIELDS = Batch._fields


class ReplayBuffer:
    """The last `capacity` transitions (s, a, r, s', terminated); the oldest is overwritten first.

    Arrays are allocated once, so adding a transition is a few element writes and sampling is one
    fancy-indexing gather per array. `terminated` is stored as 0/1 float32, ready for the target formula.
    Observations are gathered as `obs_dtype`, and kept as `stored_obs_dtype` if given: uint8 images take a
    quarter of float32's memory (84 x 84 x 3 a transition: 42 KB, not 169 KB), as in SB3.
    """

    def __init__(
        self,
        capacity: int,
        obs_shape: tuple[int, ...],
        obs_dtype: np.dtype,
        action_shape: tuple[int, ...] = (),
        action_dtype: np.dtype = np.int32,
        stored_obs_dtype: np.dtype | None = None,
    ) -> None:
        if capacity <= 0:
            raise ValueError(f"capacity must be positive, got {capacity}")
        self.capacity = int(capacity)
        self.obs_dtype = np.dtype(obs_dtype)
        self.obs = np.zeros((self.capacity, *obs_shape), stored_obs_dtype or obs_dtype)
        self.next_obs = np.zeros_like(self.obs)
        self.actions = np.zeros((self.capacity, *action_shape), action_dtype)
        self.rewards = np.zeros(self.capacity, np.float32)
        self.terminated = np.zeros(self.capacity, np.float32)
        self.pos = 0
        """Where the next transition goes."""
        self.size = 0
        """How many transitions the buffer holds (at most capacity)."""

    def keep_obs_as(self, dtype: np.dtype) -> None:
        """Hold the observations as `dtype` from now on (float32, when an integer Box's env gives floats)."""
        self.obs, self.next_obs = self.obs.astype(dtype), self.next_obs.astype(dtype)

    def __len__(self) -> int:
        return self.size

    def add(
        self, obs: np.ndarray, action: int | np.ndarray, reward: float, next_obs: np.ndarray, terminated: bool
    ) -> None:
        i = self.pos
        self.obs[i] = obs
        self.actions[i] = action
        self.rewards[i] = reward
        self.next_obs[i] = next_obs
        self.terminated[i] = terminated
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample_indices(self, shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
        """Uniform indices of held transitions, with replacement, drawn from the caller's stream."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        return rng.integers(0, self.size, size=shape)

    def gather(self, indices: np.ndarray) -> Batch:
        batch = Batch(*(getattr(self, name)[indices] for name in FIELDS))
        if self.obs.dtype == self.obs_dtype:
            return batch
        return batch._replace(
            obs=batch.obs.astype(self.obs_dtype), next_obs=batch.next_obs.astype(self.obs_dtype)
        )

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        return self.gather(self.sample_indices((batch_size,), rng))

    # ---- saving -------------------------------------------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        """The held transitions (only the filled part) and the write position, as arrays for an .npz."""
        held = {name: getattr(self, name)[: self.size] for name in FIELDS}
        return {**held, "pos": np.asarray(self.pos, np.int64), "size": np.asarray(self.size, np.int64)}

    def set_state(self, arrays: dict[str, np.ndarray]) -> None:
        """Restore `state()`'s arrays, checking every shape and dtype kind against this buffer first."""
        missing = [k for k in (*FIELDS, "pos", "size") if k not in arrays]
        if missing:
            raise ValueError(f"replay buffer state lacks {missing[0]!r}")
        size, pos = int(arrays["size"]), int(arrays["pos"])
        if not (
            0 <= size <= self.capacity and 0 <= pos < self.capacity and (size == self.capacity or pos == size)
        ):
            raise ValueError(
                f"replay buffer state has size {size}, pos {pos}, which do not fit capacity {self.capacity}"
            )
        widen = self.obs.dtype.kind in "ui" and arrays["obs"].dtype.kind == "f"  # saved as floats
        for name in FIELDS:
            mine, value = getattr(self, name), arrays[name]
            older = widen and name in ("obs", "next_obs")
            if value.shape != (size, *mine.shape[1:]) or (value.dtype.kind != mine.dtype.kind and not older):
                raise ValueError(
                    f"replay buffer {name} has shape {value.shape} ({value.dtype}), "
                    f"expected {(size, *mine.shape[1:])} ({mine.dtype})"
                )
            if value.dtype.kind == "f" and not np.isfinite(value).all():  # training never stores one
                raise ValueError(f"replay buffer {name} holds NaN or infinite values")
        if widen:  # checked first, changed after: a refused state leaves the buffer as it was
            self.keep_obs_as(self.obs_dtype)
        for name in FIELDS:
            getattr(self, name)[:size] = arrays[name]
        self.size, self.pos = size, pos

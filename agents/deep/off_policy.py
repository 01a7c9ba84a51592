"""What DQN, DDPG and TD3 share: one env, a replay buffer, blocks of updates, target networks, saves.

The loop of every step: act (the subclass's exploration: epsilon-greedy, or action noise; uniform random
actions before `learning_starts` where the subclass says so), store (s, a, r, s', terminated), and every
`train_freq` env steps after `learning_starts` run one block of `gradient_steps` updates on minibatches
drawn uniformly from the buffer (indices drawn for the whole block at once with the agent's generator, so
the block is one call of one traced function of fixed shapes). The subclass writes that update.

Networks: `networks` names the online models (attribute -> builder method); each gets a target twin,
cloned from its architecture and given its weights, updated by `networks.polyak_update` (DQN: every
`target_update_interval` env steps; DDPG and TD3: inside their update). A save holds `<name>.keras` per
online network (a plain Keras model), `targets.npz`, `optimizers.npz`, `replay.npz` and `state.npz`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import keras
import numpy as np
import tensorflow as tf

from agents import saving
from agents.base import Agent
from agents.deep import model_files, networks
from agents.deep.fast_forward import FastForward
from agents.replay import Batch, ReplayBuffer


class OffPolicyAgent(Agent):
    """Learning from replay; subclasses set `networks` and `acting_network`, and write the update."""

    max_seed = networks.MAX_SEED  # Keras's limit (the module: read before the attribute below shadows it)
    networks: ClassVar[dict[str, str]] = {}
    """Online network attribute -> the method that builds it (e.g. {"q_network": "build_q_network"})."""
    acting_network: ClassVar[str] = ""
    """The network `predict` and exploration run (through the fast numpy path where it applies)."""

    # ---- setup ----------------------------------------------------------------------------------------
    def _setup(self) -> None:
        c = self.config
        networks.seed_everything(self.seed)
        space = self.observation_space
        self._obs_shape = () if isinstance(space, gym.spaces.Discrete) else tuple(space.shape)
        self._obs_dtype = networks.observation_dtype(space)
        if isinstance(self.action_space, gym.spaces.Discrete):
            action_shape, action_dtype = (), np.int32
        else:
            action_shape, action_dtype = tuple(self.action_space.shape), np.float32
        stored = space.dtype if isinstance(space, gym.spaces.Box) and space.dtype.kind in "ui" else None
        self.replay_buffer = ReplayBuffer(
            c.buffer_size, self._obs_shape, self._obs_dtype, action_shape, action_dtype, stored
        )  # an integer Box (images) is kept as it came (floats from its env, or an older save: as floats)
        online = {name: getattr(self, builder)() for name, builder in self.networks.items()}
        self._install(online, targets=None, optimizer_arrays=None)
        self._obs: np.ndarray | None = None

    def _install(
        self,
        online: dict[str, keras.Model],
        targets: dict[str, np.ndarray] | None,
        optimizer_arrays: dict[str, np.ndarray] | None,
    ) -> None:
        """Use these online networks: their targets (copies, or the saved weights), optimisers, update."""
        model_files.install(self, **online)
        self._check_networks()
        self.target_networks = {}
        for name, model in online.items():
            target = networks.clone_network(model)
            if targets is None:
                networks.copy_weights(model, target)
            else:
                model_files.set_weight_arrays(name, target, targets, "targets.npz")
            networks.finalize_weights(target)
            self.target_networks[name] = target
        self.optimizers = self._make_optimizers()
        for name, (optimizer, variables) in self.optimizers.items():  # a save's: on what it was built on
            model_files.set_optimizer_arrays(name, optimizer, variables, optimizer_arrays, self._weights())
        self._compile()
        self._acting = FastForward(getattr(self, self.acting_network), self.observation_space)
        online_networks = [getattr(self, name) for name in self.networks]
        self._retrace = model_files.Retrace(online_networks, [o for o, _ in self.optimizers.values()])

    def _weights(self) -> list[Any]:
        """Every weight of the online networks, in order: a save records the places of what each optimiser
        was built on, so a layer frozen since (trainable=False) does not make its state unloadable."""
        return [w for name in self.networks for w in getattr(self, name).weights]

    # ---- what subclasses provide ----------------------------------------------------------------------
    def _check_networks(self) -> None:
        """Raise ValueError when a network's outputs do not fit the spaces."""

    def _make_optimizers(self) -> dict[str, tuple[keras.optimizers.Optimizer, list[Any]]]:
        """Optimiser name -> (optimiser, the variables it trains)."""
        raise NotImplementedError

    def _compile(self) -> None:
        """Trace the update for the networks in use (called again after a load installs saved ones)."""
        raise NotImplementedError

    def _batch_signature(self) -> list[tf.TensorSpec]:
        """The update's inputs: a block of (gradient_steps, batch_size) transitions, as the buffer holds them.

        Fixed shapes and dtypes, so the update is traced once: a retraced tf.function is slower than eager.
        """
        c, buffer = self.config, self.replay_buffer
        block = (c.gradient_steps, c.batch_size)

        def spec(array: np.ndarray) -> tf.TensorSpec:
            return tf.TensorSpec(block + array.shape[1:], tf.as_dtype(array.dtype))

        return [spec(getattr(buffer, name)) for name in Batch._fields]

    def _explore(self, obs: np.ndarray) -> np.ndarray | int:
        """The action to take in training (as stored in the buffer)."""
        raise NotImplementedError

    def _env_action(self, action: np.ndarray | int) -> Any:
        """A stored action as the env takes it."""
        return action

    def _update_block(self, batch: Batch) -> dict[str, Any]:
        """One block of updates; returns its losses (scalars) and "acting_weights" (the acting network's)."""
        raise NotImplementedError

    def _after_step(self) -> None:
        """Called after every env step and its learning (DQN syncs its target here)."""

    # ---- training -------------------------------------------------------------------------------------
    def _checked(self, obs: Any, step: int) -> np.ndarray:
        """The observation as an array of its own; a non-finite one is refused, naming the env step that gave
        it. Always a copy: an env that returns its state array and updates it in place would move the kept
        s on with its next step (every stored s was its s')."""
        arr = np.asarray(obs)
        if arr.dtype.kind not in "ui" and self.replay_buffer.obs.dtype.kind in "ui":
            self.replay_buffer.keep_obs_as(self._obs_dtype)  # an integer Box's env gave floats: kept whole
        arr = arr.astype(self._obs_dtype)
        if not np.isfinite(arr).all():
            raise FloatingPointError(f"the env returned a non-finite observation at step {step}")
        return arr

    def _step(self) -> list[tuple[float, int]]:
        c = self.config
        if self._obs is None:
            self._obs = self._checked(self._reset_env(), self.num_timesteps)
        action = self._explore(self._obs)
        next_obs, reward, terminated, truncated = self._step_env(self._env_action(action))
        next_obs = self._checked(next_obs, self.num_timesteps - 1)  # the step that gave it
        self.replay_buffer.add(self._obs, action, reward, next_obs, terminated)
        done = terminated or truncated
        self._obs = None if done else next_obs
        t = self.num_timesteps
        if t > c.learning_starts and t % c.train_freq == 0:
            self._train()
        self._after_step()
        return self._finished_episode() if done else []

    def _train(self) -> None:
        c = self.config
        if self._retrace.stale(self._learn_calls):  # a layer frozen since the last learn(): made anew
            self._compile()
        indices = self.replay_buffer.sample_indices((c.gradient_steps, c.batch_size), self.rng)
        result = self._update_block(self.replay_buffer.gather(indices))
        weights = result.pop("acting_weights")
        losses = {k: float(v) for k, v in result.items()}
        networks.check_finite(self.num_timesteps, **losses)
        self._losses = losses
        if self._acting.in_numpy:
            self._acting.refresh([w.numpy() for w in weights])

    def train_metrics(self) -> dict[str, float]:
        """Losses of the last block of updates (none before the first)."""
        return dict(getattr(self, "_losses", {}))

    def acting_output(self, obs: np.ndarray) -> np.ndarray:
        """The acting network's output for a batch of raw observations, by the fastest exact path."""
        return self._acting(np.asarray(obs, self._obs_dtype))

    # ---- saving ---------------------------------------------------------------------------------------
    def _save(self, folder: Path) -> None:
        model_files.save_models(self._networks_to_save(folder), folder)
        targets: dict[str, np.ndarray] = {}
        for name, model in self.target_networks.items():
            targets.update(model_files.weight_arrays(name, model))
        np.savez(folder / "targets.npz", **targets)
        optimizers: dict[str, np.ndarray] = {}
        for name, (optimizer, _) in self.optimizers.items():
            optimizers.update(model_files.optimizer_arrays(name, optimizer, self._weights()))
        np.savez(folder / "optimizers.npz", **optimizers)
        np.savez(folder / "replay.npz", **self.replay_buffer.state())
        np.savez(folder / "state.npz", **self._extra_state())

    def _networks_to_save(self, folder: Path) -> dict[str, keras.Model]:
        """The online networks as their files hold them; a subclass may write what goes with them into
        `folder` (DDPG's actor gains a clip when not bounded, and its record)."""
        return {name: getattr(self, name) for name in self.networks}

    def _extra_state(self) -> dict[str, np.ndarray]:
        """What else learning depends on (noise processes, DQN's target flag), as arrays."""
        return {}

    def _set_extra_state(self, arrays: dict[str, np.ndarray]) -> None:
        """Restore `_extra_state`."""

    @classmethod
    def _read_state(cls, folder: Path) -> dict[str, Any]:
        return {
            "online": model_files.load_models(folder, cls.networks),
            "targets": saving.load_npz(folder / "targets.npz"),
            "optimizers": saving.load_npz(folder / "optimizers.npz"),
            "replay": saving.load_npz(folder / "replay.npz"),
            "extra": saving.load_npz(folder / "state.npz"),
        }

    def _set_state(self, state: dict[str, Any]) -> None:
        """Adopt the saved networks (a subclass's architecture comes back as saved) and all their state."""
        self.replay_buffer.set_state(state["replay"])
        self._install(state["online"], state["targets"], state["optimizers"])
        self._set_extra_state(state["extra"])
        self._obs = None

"""DQN (Mnih et al. 2015) with the Double DQN target (van Hasselt et al. 2016) as an option.

Each env step: act epsilon-greedily (epsilon linear in env steps), store (s, a, r, s', terminated) in the
replay buffer. Every `train_freq` steps after `learning_starts`: `gradient_steps` updates on minibatches
drawn uniformly from the buffer, minimising the Huber loss between Q(s, a) and the target of
agents.targets.dqn_targets. Every `target_update_interval` steps the target network copies the online one.

Where the time goes: a whole block of updates runs inside one tf.function (indices drawn in numpy for the
block at once, fixed shapes, so it is traced once), and a greedy action is a numpy forward pass of the
network, since a Keras or tf.function call costs far more than a small MLP itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import keras
import numpy as np
import tensorflow as tf

from agents import config as cfg
from agents import keras_utils, saving
from agents.base import Agent, linear_schedule
from agents.buffers import ReplayBuffer
from agents.numpy_forward import NumpyForward
from agents.targets import dqn_targets


@dataclass
class DQNConfig:
    gamma: float = 0.99
    """Discount factor."""
    learning_rate: float = 1e-3
    """Adam's step size."""
    buffer_size: int = 100_000
    """Transitions the replay buffer holds; the oldest are overwritten."""
    batch_size: int = 64
    """Transitions per gradient step."""
    learning_starts: int = 1000
    """Env steps of pure collection before the first update."""
    train_freq: int = 4
    """Env steps between two blocks of updates."""
    gradient_steps: int = 1
    """Updates per block, all run in one tf.function call."""
    target_update_interval: int = 1000
    """Env steps between two copies of the online network into the target network."""
    epsilon_start: float = 1.0
    """Exploration rate at step 0."""
    epsilon_end: float = 0.05
    """Exploration rate once the decay is over."""
    epsilon_decay_steps: int = 10_000
    """Env steps of the linear decay; 0 keeps epsilon_start throughout."""
    double: bool = False
    """Double DQN: the online network picks the next action, the target network values it."""
    hidden: tuple[int, ...] = (64, 64)
    """Units of the hidden layers of build_q_network's MLP."""
    activation: str = "relu"
    """Activation of the hidden layers."""
    max_grad_norm: float | None = 10.0
    """Clip the global gradient norm to this; None does not clip."""

    def check(self) -> None:
        name = "DQNConfig"
        cfg.positive(name, learning_rate=self.learning_rate)
        cfg.in_unit_interval(
            name, gamma=self.gamma, epsilon_start=self.epsilon_start, epsilon_end=self.epsilon_end
        )
        for field in ("buffer_size", "batch_size", "train_freq", "gradient_steps", "target_update_interval"):
            cfg.positive(name, **{field: getattr(self, field)})
        for field in ("learning_starts", "epsilon_decay_steps"):
            if getattr(self, field) < 0:
                raise ValueError(f"{name}: {field} must be >= 0, got {getattr(self, field)}")
        if self.max_grad_norm is not None:
            cfg.positive(name, max_grad_norm=self.max_grad_norm)
        if not self.hidden or any(u <= 0 for u in self.hidden):
            raise ValueError(f"{name}: hidden must be positive layer sizes, got {self.hidden}")


class DQN(Agent):
    """Deep Q-learning from replay with a target network; `build_q_network` may be overridden."""

    Config = DQNConfig

    @classmethod
    def check_spaces(cls, observation_space: gym.Space, action_space: gym.Space) -> None:
        if not isinstance(observation_space, (gym.spaces.Box, gym.spaces.Discrete)):
            raise ValueError(
                f"{cls.__name__} needs a Box or Discrete observation space, got {observation_space}"
            )
        if not isinstance(action_space, gym.spaces.Discrete):
            raise ValueError(f"{cls.__name__} needs a Discrete action space, got {action_space}")

    @property
    def n_actions(self) -> int:
        return int(self.action_space.n)

    def build_q_network(self) -> keras.Model:
        """Raw observations in, Q(s, .) out: an MLP with a linear head, one output per action."""
        inputs, x = keras_utils.observation_input(self.observation_space)
        x = keras_utils.mlp(x, self.config.hidden, self.config.activation)
        q_values = keras.layers.Dense(self.n_actions, name="q_values")(x)
        return keras.Model(inputs, q_values, name="q_network")

    def _setup(self) -> None:
        c = self.config
        keras_utils.seed_everything(self.seed)
        space = self.observation_space
        self._obs_shape = () if isinstance(space, gym.spaces.Discrete) else tuple(space.shape)
        self._obs_dtype = keras_utils.observation_dtype(space)
        self.replay_buffer = ReplayBuffer(c.buffer_size, self._obs_shape, self._obs_dtype)
        online, target = self.build_q_network(), self.build_q_network()
        keras_utils.copy_weights(online, target)
        self._install(online, target, optimizer_arrays=None)
        self._target_stale = False
        """True when the online network has changed since the last copy into the target."""
        self._obs: np.ndarray | None = None

    def _install(self, online: keras.Model, target: keras.Model, optimizer_arrays: dict | None) -> None:
        """Use these networks: a fresh optimiser (restored if arrays are given), the compiled functions."""
        c = self.config
        shape = tuple(online.output.shape)
        if shape[1:] != (self.n_actions,):
            raise ValueError(f"the Q-network outputs shape {shape}, expected (None, {self.n_actions})")
        self.q_network, self.target_q_network = online, target
        self.optimizer = keras.optimizers.Adam(c.learning_rate, global_clipnorm=c.max_grad_norm)
        variables = online.trainable_variables
        if optimizer_arrays is None:
            self.optimizer.build(variables)
        else:
            keras_utils.set_optimizer_arrays("adam", self.optimizer, variables, optimizer_arrays)
        block = (c.gradient_steps, c.batch_size)
        obs_spec = tf.TensorSpec(block + self._obs_shape, tf.as_dtype(self._obs_dtype))
        self._update_block = tf.function(
            self._update_block_eager,
            input_signature=[
                obs_spec,
                tf.TensorSpec(block, tf.int32),
                tf.TensorSpec(block, tf.float32),
                obs_spec,
                tf.TensorSpec(block, tf.float32),
            ],
        )
        self._sync_target = tf.function(
            lambda: [t.assign(o) for o, t in zip(online.weights, target.weights, strict=True)]
        )
        self._q_forward = NumpyForward(online)

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Q(s, .) of a batch of raw observations, by the fastest path that gives the network's output."""
        return self._q_forward(obs)

    @property
    def epsilon(self) -> float:
        c = self.config
        return linear_schedule(c.epsilon_start, c.epsilon_end, c.epsilon_decay_steps, self.num_timesteps)

    # ---- training ---------------------------------------------------------------------------------
    def _update_block_eager(self, obs, actions, rewards, next_obs, terminated) -> tuple[tf.Tensor, tf.Tensor]:
        """`gradient_steps` updates, one minibatch per leading index; the summed loss and the weights' norm.

        The norm is there because a fused MatMul+ReLU kernel can turn NaN weights into finite outputs,
        which would hide them from the loss.
        """
        c = self.config
        online, target = self.q_network, self.target_q_network
        huber = keras.losses.Huber()
        total = tf.constant(0.0)
        for i in tf.range(c.gradient_steps):
            next_q_target = target(next_obs[i], training=False)
            next_q_online = online(next_obs[i], training=False) if c.double else None
            y = dqn_targets(rewards[i], terminated[i], next_q_target, next_q_online, gamma=c.gamma)
            with tf.GradientTape() as tape:
                q = tf.gather(online(obs[i], training=True), actions[i], axis=1, batch_dims=1)
                loss = huber(tf.stop_gradient(y), q)
            grads = tape.gradient(loss, online.trainable_variables)
            self.optimizer.apply_gradients(zip(grads, online.trainable_variables, strict=True))
            total += loss
        return total, tf.linalg.global_norm(online.trainable_variables)

    def _train(self) -> None:
        c = self.config
        indices = self.replay_buffer.sample_indices((c.gradient_steps, c.batch_size), self.rng)
        obs, actions, rewards, next_obs, terminated = self.replay_buffer.gather(indices)
        loss, norm = self._update_block(obs, actions, rewards, next_obs, terminated)
        keras_utils.check_finite(self.num_timesteps, loss=loss, weight_norm=norm)
        self._q_forward.refresh()
        self._target_stale = True

    def _as_obs(self, obs: Any, what: str) -> np.ndarray:
        arr = np.asarray(obs, self._obs_dtype)
        if not np.isfinite(arr).all():
            raise ValueError(f"the env returned a non-finite {what} at step {self.num_timesteps}: {obs!r}")
        return arr

    def _step(self) -> list[tuple[float, int]]:
        c = self.config
        if self._obs is None:
            obs, _ = self.env.reset(seed=self._reset_seed())
            self._obs = self._as_obs(obs, "observation")
            self._begin_episode()
        if self.rng.random() < self.epsilon:
            action = int(self.rng.integers(self.n_actions))
        else:
            action = int(np.argmax(self.q_values(self._obs[None])[0]))
        next_obs, reward, terminated, truncated, _ = self.env.step(action + int(self.action_space.start))
        next_obs, reward = self._as_obs(next_obs, "observation"), float(reward)
        if not math.isfinite(reward):
            raise ValueError(f"the env returned a non-finite reward {reward} at step {self.num_timesteps}")
        self.replay_buffer.add(self._obs, action, reward, next_obs, terminated)
        finished = self._end_step(reward, terminated or truncated)
        if not finished:
            self._obs = next_obs
        t = self.num_timesteps
        if t > c.learning_starts and t % c.train_freq == 0:
            self._train()
        if self._target_stale and t % c.target_update_interval == 0:
            self._sync_target()
            self._target_stale = False
        return finished

    def _act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        greedy = np.argmax(self.q_values(obs.astype(self._obs_dtype)), axis=1)
        if not deterministic:
            rng, eps = self.predict_rng, self.epsilon
            for i in range(len(greedy)):
                if rng.random() < eps:
                    greedy[i] = rng.integers(self.n_actions)
        return greedy.astype(np.int64) + int(self.action_space.start)

    # ---- saving -----------------------------------------------------------------------------------
    def _save(self, folder: Path) -> None:
        self.q_network.save(folder / "q_network.keras")
        target = {f"w/{i}": v.numpy() for i, v in enumerate(self.target_q_network.weights)}
        np.savez(folder / "target.npz", stale=np.asarray(self._target_stale), **target)
        np.savez(folder / "replay.npz", **self.replay_buffer.state())
        np.savez(folder / "optimizer.npz", **keras_utils.optimizer_arrays("adam", self.optimizer))

    @classmethod
    def _read_state(cls, folder: Path) -> dict[str, Any]:
        online = keras_utils.load_model(folder / "q_network.keras")
        target = keras_utils.load_model(folder / "q_network.keras")  # the same architecture, own weights
        weights = saving.load_npz(folder / "target.npz", ("stale",))
        values = [weights.get(f"w/{i}") for i in range(len(target.weights))]
        if any(v is None or v.shape != tuple(w.shape) for v, w in zip(values, target.weights, strict=True)):
            raise ValueError(f"{folder}/target.npz does not fit the network in q_network.keras")
        for v, w in zip(values, target.weights, strict=True):
            w.assign(v)
        return {
            "online": online,
            "target": target,
            "target_stale": bool(weights["stale"]),
            "replay": saving.load_npz(folder / "replay.npz"),
            "optimizer": saving.load_npz(folder / "optimizer.npz"),
        }

    def _set_state(self, state: dict[str, Any]) -> None:
        self.replay_buffer.set_state(state["replay"])
        self._install(state["online"], state["target"], state["optimizer"])
        self._target_stale = state["target_stale"]
        self._obs = None

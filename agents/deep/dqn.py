"""DQN (Mnih et al. 2015) with the Double DQN target (van Hasselt et al. 2016) as an option.

Each env step: act epsilon-greedily (epsilon linear in env steps), store the transition. Every `train_freq`
steps after `learning_starts`: `gradient_steps` updates minimising the Huber loss between Q(s, a) and the
target of `dqn_targets`. Every `target_update_interval` steps the target network moves to the online one
(`tau` = 1: a copy). The loop, the replay buffer and saving are agents/deep/off_policy.py's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import keras
import numpy as np
import tensorflow as tf

from agents import config as cfg
from agents import saving
from agents.config import linear_schedule
from agents.deep import graph_calls, model_files, networks
from agents.deep.off_policy import OffPolicyAgent
from agents.env_checks import check_space
from agents.replay import Batch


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
    """Env steps between two moves of the target network towards the online one."""
    tau: float = 1.0
    """How far each move goes (Polyak averaging); 1 copies the online network."""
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
    torch_init: bool = False
    """PyTorch's default Linear init (weights and biases uniform in +-1/sqrt(fan_in)), as SB3's DQN starts;
    False: Keras' default (Glorot uniform, zero biases)."""
    torch_adam: bool = False
    """Adam as PyTorch (SB3's DQN) steps it: epsilon 1e-8 added to the bias-corrected sqrt(v)
    (`networks.torch_adam`); False: Keras' Adam, epsilon 1e-7 outside the correction."""
    max_grad_norm: float | None = 10.0
    """Clip the global gradient norm to this; None does not clip."""
    scale_observations: bool = False
    """Map each observation feature from the Box's finite bounds to [-1, 1] in the default build_q_network's
    first layer (`networks.scaled_to_bounds`; an override builds its own). No preset: bench/tuning_dqn.md."""

    def check(self, name: str) -> None:
        """Raise ValueError naming the agent (`name`) and the first value out of range."""
        cfg.positive(name, learning_rate=self.learning_rate, tau=self.tau)
        cfg.in_unit_interval(
            name,
            gamma=self.gamma,
            tau=self.tau,
            epsilon_start=self.epsilon_start,
            epsilon_end=self.epsilon_end,
        )
        cfg.positive(
            name, buffer_size=self.buffer_size, batch_size=self.batch_size, train_freq=self.train_freq
        )
        cfg.positive(
            name, gradient_steps=self.gradient_steps, target_update_interval=self.target_update_interval
        )
        cfg.non_negative(
            name, learning_starts=self.learning_starts, epsilon_decay_steps=self.epsilon_decay_steps
        )
        if self.max_grad_norm is not None:
            cfg.positive(name, max_grad_norm=self.max_grad_norm)
        cfg.layer_sizes(name, self.hidden)
        cfg.activation(name, self.activation)


def dqn_targets(
    rewards: tf.Tensor,
    terminated: tf.Tensor,
    next_q_target: tf.Tensor,
    next_q_online: tf.Tensor | None = None,
    *,
    gamma: float,
) -> tf.Tensor:
    """TD targets of a batch: y = r + gamma (1 - terminated) Q_target(s', a*), a* by the target network.

    With `next_q_online` (Double DQN) the online network picks a* and the target network values it, which
    removes the max operator's upward bias. Only termination stops the bootstrap, never truncation.
    """
    if next_q_online is None:
        next_value = tf.reduce_max(next_q_target, axis=1)
    else:
        next_actions = tf.argmax(next_q_online, axis=1, output_type=tf.int32)
        next_value = networks.select(next_q_target, next_actions)
    return rewards + gamma * (1.0 - terminated) * next_value


class DQN(OffPolicyAgent):
    """Deep Q-learning from replay with a target network; `build_q_network` may be overridden."""

    Config = DQNConfig
    networks: ClassVar[dict[str, str]] = {"q_network": "build_q_network"}
    acting_network = "q_network"
    q_network = model_files.Network()
    _target_stale = False
    """True when the online network has changed since the target last moved towards it."""
    _target_synced_in = -1
    """The learn() call of the target's last move: a user's set_weights or fit between calls is unseen."""

    @classmethod
    def check_spaces(cls, observation_space: gym.Space, action_space: gym.Space) -> None:
        check_space(cls.__name__, "observation", observation_space, gym.spaces.Box, gym.spaces.Discrete)
        check_space(cls.__name__, "action", action_space, gym.spaces.Discrete)

    @property
    def n_actions(self) -> int:
        return int(self.action_space.n)

    @property
    def target_q_network(self) -> keras.Model:
        return self.target_networks["q_network"]

    @property
    def optimizer(self) -> keras.optimizers.Optimizer:
        return self.optimizers["optimizer"][0]

    def build_q_network(self) -> keras.Model:
        """Raw observations in, Q(s, .) out: an MLP with a linear head, one output per action."""
        inputs, x = networks.observation_input(self.observation_space)
        c = self.config
        if c.scale_observations:
            owner = f"{type(self).__name__}(scale_observations=True)"
            x = networks.scaled_to_bounds(x, self.observation_space, "obs_scale", owner)
        x = networks.mlp(x, c.hidden, c.activation, torch_init=c.torch_init)
        q_values = networks.dense_on(
            x, self.n_actions, name="q_values", torch_init=c.torch_init, dtype="float32"
        )
        return keras.Model(inputs, q_values, name="q_network")

    def _check_networks(self) -> None:
        networks.check_model(self.q_network, "Q-network", 1, self.observation_space, output=(self.n_actions,))

    def _make_optimizers(self) -> dict[str, tuple[keras.optimizers.Optimizer, list[Any]]]:
        c = self.config
        make = networks.torch_adam if c.torch_adam else keras.optimizers.Adam
        adam = make(c.learning_rate, global_clipnorm=c.max_grad_norm)
        return {"optimizer": (adam, self.q_network.trainable_variables)}

    def _compile(self) -> None:
        self._update = tf.function(self._update_step, input_signature=self._batch_signature())
        self._run_update = graph_calls.concrete(self._update)
        online, target = self.q_network, self.target_networks["q_network"]
        sync = tf.function(lambda: networks.polyak_update(online.weights, target.weights, self.config.tau))
        self._sync_target = graph_calls.concrete(sync)  # no retracing warning in a loop over seeds

    @property
    def epsilon(self) -> float:
        c = self.config
        return linear_schedule(c.epsilon_start, c.epsilon_end, c.epsilon_decay_steps, self.num_timesteps)

    # ---- training -------------------------------------------------------------------------------------
    def _update_step(self, obs, actions, rewards, next_obs, terminated) -> dict[str, Any]:
        """`gradient_steps` updates, one minibatch per leading index: the summed loss, the weights' norm.

        The norm is there because a fused MatMul+ReLU kernel can turn NaN weights into finite outputs,
        which would hide them from the loss.
        """
        c = self.config
        online, target = self.q_network, self.target_networks["q_network"]
        optimizer = self.optimizers["optimizer"][0]
        huber = keras.losses.Huber(dtype="float32")  # not floatx: a float64 one would not add to float32
        total_loss = tf.constant(0.0)
        for i in tf.range(c.gradient_steps):
            next_q_target = target(next_obs[i], training=False)
            next_q_online = online(next_obs[i], training=False) if c.double else None
            y = dqn_targets(rewards[i], terminated[i], next_q_target, next_q_online, gamma=c.gamma)
            with tf.GradientTape() as tape:
                q_taken = networks.select(online(obs[i], training=True), actions[i])
                loss = huber(tf.stop_gradient(y), q_taken) + networks.penalty(online)
            grads = tape.gradient(loss, online.trainable_variables)
            networks.apply_gradients(optimizer, grads, online.trainable_variables)
            total_loss += loss
        return {
            "loss": total_loss / c.gradient_steps,
            "weight_norm": tf.linalg.global_norm(online.trainable_variables),
            "acting_weights": [tf.identity(w) for w in online.weights],
        }

    def _update_block(self, batch: Batch) -> dict[str, Any]:
        self._target_stale = True
        return self._run_update(*batch)

    def _after_step(self) -> None:
        # A copy (tau 1) of a network that has not trained since the last one changes nothing, so it is
        # skipped; a soft update still moves the target towards it, as SB3's every target_update_interval.
        # The first interval of each learn() copies: the user may have set the weights between calls.
        moves = self._target_stale or self.config.tau != 1.0 or self._target_synced_in != self._learn_calls
        if moves and self.num_timesteps % self.config.target_update_interval == 0:
            self._sync_target()
            self._target_stale, self._target_synced_in = False, self._learn_calls

    def _explore(self, obs: np.ndarray) -> int:
        if self.rng.random() < self.epsilon:
            return int(self.rng.integers(self.n_actions))
        return int(np.argmax(self.acting_output(obs[None])[0]))

    def _env_action(self, action: int) -> int:
        return action + int(self.action_space.start)

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Q(s, .) of a batch of raw observations."""
        return self.acting_output(obs)

    # ---- prediction -----------------------------------------------------------------------------------
    def _act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        greedy = np.argmax(self.q_values(obs), axis=1)
        if not deterministic:
            rng, eps = self.predict_rng, self.epsilon
            for i in range(len(greedy)):
                if rng.random() < eps:
                    greedy[i] = rng.integers(self.n_actions)
        return greedy.astype(np.int64) + int(self.action_space.start)

    # ---- saving ---------------------------------------------------------------------------------------
    def _extra_state(self) -> dict[str, np.ndarray]:
        return {"target_stale": np.asarray(self._target_stale)}

    def _set_extra_state(self, arrays: dict[str, np.ndarray]) -> None:
        self._target_stale = bool(arrays.get("target_stale", False))

    @classmethod
    def _read_state(cls, folder: Path) -> dict[str, Any]:
        if not (folder / "target.npz").is_file():
            return super()._read_state(folder)
        # Format 1 (version 0.1): target.npz ("w/i", "stale") and optimizer.npz ("adam/i").
        target = saving.load_npz(folder / "target.npz", ("stale",))
        optimizer = saving.load_npz(folder / "optimizer.npz")
        return {
            "online": {"q_network": model_files.load_model(folder / "q_network.keras")},
            "targets": {k.replace("w/", "q_network/"): v for k, v in target.items() if k != "stale"},
            "optimizers": {k.replace("adam/", "optimizer/"): v for k, v in optimizer.items()},
            "replay": saving.load_npz(folder / "replay.npz"),
            "extra": {"target_stale": target["stale"]},
        }

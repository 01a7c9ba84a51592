"""DDPG (Lillicrap et al. 2016): a Q critic guiding a deterministic actor, both learning from replay.

Each env step: act mu(s) plus exploration noise (uniform random actions for the first `learning_starts`
steps), store the transition. Every `train_freq` steps after `learning_starts`: `gradient_steps` updates,
each one critic step towards y = r + gamma (1 - terminated) Q'(s', mu'(s')), one actor step up the
critic's gradient (maximise Q(s, mu(s))), then the target networks mu', Q' move by Polyak averaging (`tau`).
The loop, the replay buffer and saving are agents/deep/off_policy.py's; TD3 (agents/deep/td3.py) is this
agent with twin critics, target policy smoothing and delayed actor updates.

Actions: the actor ends in tanh rescaled to the action bounds, so it gives the env's action itself; the
critic rescales the action it takes back to [-1, 1] (what SB3's critic sees), and exploration noise is
measured in that unit range too (noise_std 0.1 = a tenth of half the range), as SB3 and rl-zoo3 measure it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Literal

import gymnasium as gym
import keras
import numpy as np
import tensorflow as tf

from agents import config as cfg
from agents.config import linear_schedule
from agents.deep import bounds, graph_calls, model_files, networks
from agents.deep.noise import make_noise
from agents.deep.off_policy import OffPolicyAgent
from agents.env_checks import check_space
from agents.replay import Batch


@dataclass
class DDPGConfig:
    gamma: float = 0.99
    """Discount factor."""
    learning_rate: float = 1e-3
    """Adam's step size, actor and critic alike (SB3's single learning_rate)."""
    buffer_size: int = 1_000_000
    """Transitions the replay buffer holds; the oldest are overwritten."""
    batch_size: int = 256
    """Transitions per gradient step."""
    learning_starts: int = 100
    """Env steps of uniformly random actions before the first update."""
    train_freq: int = 1
    """Env steps between two blocks of updates."""
    gradient_steps: int = 1
    """Updates per block, all run in one tf.function call."""
    tau: float = 0.005
    """How far the target networks move towards the online ones after each update (Polyak averaging)."""
    action_noise: Literal["normal", "ornstein-uhlenbeck"] = "normal"
    """Exploration noise: independent Gaussian, or temporally correlated Ornstein-Uhlenbeck (SB3's)."""
    noise_std: float = 0.1
    """The noise's sigma in every action dimension, relative to half the action range; 0 explores none."""
    noise_std_final: float | None = None
    """Where sigma ends: it falls linearly from `noise_std` over `noise_decay_steps` env steps, then stays
    (rl-zoo3's noise_std_final). None keeps it at `noise_std`."""
    noise_decay_steps: int = 0
    """Env steps of that fall, from the start of training (counted as DQN counts epsilon's decay)."""
    hidden: tuple[int, ...] = (400, 300)
    """Units of the hidden layers of build_actor's and build_critic's MLPs."""
    activation: str = "relu"
    """Activation of the hidden layers."""
    dtype_policy: Literal["float32", "mixed_bfloat16", "auto"] = "float32"
    """Keras dtype policy of the hidden layers after the first (the big matrix products): mixed_bfloat16
    multiplies in bfloat16 with float32 weights and optimiser, faster only where the CPU has bfloat16
    instructions; "auto" picks it there and float32 elsewhere (`networks.resolve_dtype_policy`)."""

    def check(self, name: str) -> None:
        """Raise ValueError naming the agent (`name`) and the first value out of range."""
        cfg.positive(name, learning_rate=self.learning_rate, tau=self.tau)
        cfg.in_unit_interval(name, gamma=self.gamma, tau=self.tau)
        cfg.positive(name, buffer_size=self.buffer_size, batch_size=self.batch_size)
        cfg.positive(name, train_freq=self.train_freq, gradient_steps=self.gradient_steps)
        cfg.non_negative(name, learning_starts=self.learning_starts, noise_std=self.noise_std)
        if self.noise_std_final is not None:
            cfg.non_negative(name, noise_std_final=self.noise_std_final)
            cfg.positive(name, noise_decay_steps=self.noise_decay_steps)
        elif self.noise_decay_steps:
            raise ValueError(f"{name}: noise_decay_steps needs a noise_std_final to fall to")
        cfg.layer_sizes(name, self.hidden)
        cfg.activation(name, self.activation)


class DDPG(OffPolicyAgent):
    """Deterministic policy gradient from replay; `build_actor` and `build_critic` may be overridden."""

    Config = DDPGConfig
    networks: ClassVar[dict[str, str]] = {"actor": "build_actor", "critic": "build_critic"}
    acting_network = "actor"
    actor, critic = model_files.Network(), model_files.Network()

    @classmethod
    def check_spaces(cls, observation_space: gym.Space, action_space: gym.Space) -> None:
        check_space(cls.__name__, "observation", observation_space, gym.spaces.Box)
        if not isinstance(action_space, gym.spaces.Box) or len(action_space.shape) != 1:
            raise ValueError(f"{cls.__name__} needs a one-dimensional Box action space, got {action_space}")
        check_space(cls.__name__, "action", action_space, gym.spaces.Box)  # (0,): no actions
        half_range = (np.asarray(action_space.high, np.float64) - action_space.low) / 2  # float32 holds it?
        if not (np.isfinite(half_range).all() and (half_range < np.finfo(np.float32).max / 4).all()):
            raise ValueError(
                f"{cls.__name__} needs finite action bounds (a range float32 holds), got {action_space}"
            )

    def _setup(self) -> None:
        space = self.action_space
        self._low = np.asarray(space.low, np.float32)
        self._high = np.asarray(space.high, np.float32)
        self._half_range = (self._high - self._low) / 2
        self._middle = (self._high + self._low) / 2
        self._noise = make_noise(self.config.action_noise, self.config.noise_std, space.shape[0])
        super()._setup()

    @property
    def critics(self) -> list[keras.Model]:
        """Every online critic (DDPG has one; TD3 its twins)."""
        return [self.critic]

    # ---- networks -------------------------------------------------------------------------------------
    def build_actor(self) -> keras.Model:
        """Raw observations in, the action out: an MLP, tanh to [-1, 1], rescaled to the action bounds."""
        inputs, x = networks.observation_input(self.observation_space)
        x = self._hidden_layers(x)
        unit = networks.dense(self.action_space.shape[0], "tanh", name="unit_action", dtype="float32")(x)
        scale, offset = self._half_range.tolist(), self._middle.tolist()
        action = keras.layers.Rescaling(scale, offset=offset, name="action", dtype="float32")(unit)
        return keras.Model(inputs, action, name="actor")

    def build_critic(self) -> keras.Model:
        """[observations, actions] in, Q(s, a) out, shape (batch, 1); actions enter rescaled to [-1, 1]."""
        obs_input, features = networks.observation_input(self.observation_space)
        action_input = keras.Input(shape=self.action_space.shape, name="action")
        unit_action = networks.scaled_to_bounds(
            action_input, self.action_space, "unit_action", type(self).__name__
        )
        x = self._hidden_layers(
            keras.layers.Concatenate(name="obs_action", dtype="float32")([features, unit_action])
        )
        q_value = networks.dense(1, name="q_value", dtype="float32")(x)
        return keras.Model([obs_input, action_input], q_value, name="critic")

    def _hidden_layers(self, x: keras.KerasTensor) -> keras.KerasTensor:
        """`hidden_0`, `hidden_1`, ...; the first stays float32: raw inputs are never rounded to bfloat16."""
        c = self.config
        products = networks.resolve_dtype_policy(c.dtype_policy)  # "auto" reads the CPU's flags once
        for i, units in enumerate(c.hidden):
            policy = "float32" if i == 0 else products
            x = networks.dense(units, c.activation, name=f"hidden_{i}", dtype=policy)(x)
        return x

    def _check_networks(self) -> None:
        networks.check_model(self.actor, "actor", 1, self.observation_space, output=self.action_space.shape)
        for critic in self.critics:  # its two inputs' shapes are checked here, in the order they come
            networks.check_model(critic, f"critic {critic.name!r}", 2, output=(1,))
            given = [tuple(x.shape[1:]) for x in critic.inputs]  # a list in this order: a dict's are sorted
            wanted = [self.observation_space.shape, self.action_space.shape]
            if given != wanted:
                raise ValueError(
                    f"the critic {critic.name!r} takes inputs of shapes {given}; expected [observations, "
                    f"actions] of shapes {wanted}, in that order"
                )

    def _make_optimizers(self) -> dict[str, tuple[keras.optimizers.Optimizer, list[Any]]]:
        actor_optimizer = (self._adam(), self.actor.trainable_variables)
        critic_optimizer = (self._adam(), self.critic_variables)  # TD3: one Adam over both twins, as SB3
        return {"actor_optimizer": actor_optimizer, "critic_optimizer": critic_optimizer}

    @property
    def critic_variables(self) -> list[Any]:
        """What the critics' optimiser steps (read when the update is traced: a layer frozen before stays so),
        each variable once: twins that share a layer (an encoder, say) must not step it twice an update."""
        return list({id(v): v for critic in self.critics for v in critic.trainable_variables}.values())

    def _adam(self) -> keras.optimizers.Optimizer:
        return keras.optimizers.Adam(self.config.learning_rate, epsilon=1e-8)  # torch's epsilon, as SB3

    def _compile(self) -> None:
        # A user's actor not bounded by construction: its target actions are clipped to the bounds, which
        # are the only actions the critic ever saw (TD3 clips its smoothed ones anyway; SB3's tanh bounds).
        self._clip_target_actions = not bounds.is_bounded(self.actor, self._low, self._high)
        self._update = tf.function(self._update_step, input_signature=self._batch_signature())
        self._run_update = graph_calls.concrete(self._update)

    # ---- training -------------------------------------------------------------------------------------
    def td_targets(self, rewards: tf.Tensor, next_obs: tf.Tensor, terminated: tf.Tensor) -> tf.Tensor:
        """y = r + gamma (1 - terminated) Q'(s', mu'(s')); only termination stops the bootstrap."""
        target_actor, target_critic = self.target_networks["actor"], self.target_networks["critic"]
        next_obs = tf.convert_to_tensor(next_obs)  # (a no-op in the traced update; numpy when called eagerly)
        next_actions = target_actor(next_obs, training=False)
        if self._clip_target_actions:
            next_actions = tf.clip_by_value(next_actions, self._low, self._high)
        next_q = target_critic([next_obs, next_actions], training=False)[:, 0]
        return rewards + self.config.gamma * (1.0 - terminated) * next_q

    def _update_step(self, obs, actions, rewards, next_obs, terminated) -> dict[str, Any]:
        """`gradient_steps` updates, one minibatch per leading index: mean losses, weights' norm, the actor.

        The norm is there because a fused MatMul+ReLU kernel can turn NaN weights into finite outputs,
        which would hide them from the losses.
        """
        c = self.config
        actor, critic = self.actor, self.critic
        actor_optimizer = self.optimizers["actor_optimizer"][0]
        critic_optimizer = self.optimizers["critic_optimizer"][0]
        critic_loss_sum, actor_loss_sum = tf.constant(0.0), tf.constant(0.0)
        for i in tf.range(c.gradient_steps):
            y = self.td_targets(rewards[i], next_obs[i], terminated[i])
            with tf.GradientTape() as tape:
                q = critic([obs[i], actions[i]], training=True)[:, 0]
                critic_loss = tf.reduce_mean(tf.square(y - q)) + networks.penalty(critic)
            grads = tape.gradient(critic_loss, critic.trainable_variables)
            networks.apply_gradients(critic_optimizer, grads, critic.trainable_variables)

            with tf.GradientTape() as tape:
                q_of_policy = critic([obs[i], actor(obs[i], training=True)], training=False)
                actor_loss = -tf.reduce_mean(q_of_policy) + networks.penalty(actor)
            grads = tape.gradient(actor_loss, actor.trainable_variables)
            networks.apply_gradients(actor_optimizer, grads, actor.trainable_variables)

            self._update_targets()
            critic_loss_sum += critic_loss
            actor_loss_sum += actor_loss
        return {
            "critic_loss": critic_loss_sum / c.gradient_steps,
            "actor_loss": actor_loss_sum / c.gradient_steps,
            "weight_norm": tf.linalg.global_norm([*actor.trainable_variables, *critic.trainable_variables]),
            "acting_weights": [tf.identity(w) for w in actor.weights],
        }

    def _update_targets(self) -> None:
        """Every target network moves `tau` of the way to its online twin."""
        for name, target in self.target_networks.items():
            networks.polyak_update(getattr(self, name).weights, target.weights, self.config.tau)

    def _update_block(self, batch: Batch) -> dict[str, Any]:
        return self._run_update(*batch)

    def _reset_env(self) -> Any:
        self._noise.reset()  # an Ornstein-Uhlenbeck process restarts with every episode
        return super()._reset_env()

    def _explore(self, obs: np.ndarray) -> np.ndarray:
        """Uniform random actions before `learning_starts`; then mu(s) plus noise, clipped to the bounds."""
        c = self.config
        if self.num_timesteps < c.learning_starts:
            return self.rng.uniform(self._low, self._high).astype(np.float32)
        if c.noise_std_final is not None:  # a function of the step count, so a resumed run is exact
            sigma = linear_schedule(c.noise_std, c.noise_std_final, c.noise_decay_steps, self.num_timesteps)
            self._noise.sigma[...] = sigma  # in place: the noise owns its sigma array
        action = self.acting_output(obs[None])[0] + self._half_range * self._noise(self.rng)
        return np.clip(action, self._low, self._high).astype(np.float32)

    def _env_action(self, action: np.ndarray) -> np.ndarray:
        # _explore clipped it to the float32 bounds: a float32 Box's own (every preset's), so it goes as it is
        return action if self.action_space.dtype == np.float32 else bounds.in_space(action, self.action_space)

    # ---- prediction -----------------------------------------------------------------------------------
    def _act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        """mu(s), clipped to the bounds as the env got it in training: a user's `build_actor` need not end
        in tanh (SB3 clips too). The policy is deterministic, so `deterministic` changes nothing."""
        return bounds.in_space(self.acting_output(obs), self.action_space)

    # ---- saving ---------------------------------------------------------------------------------------
    def _networks_to_save(self, folder: Path) -> dict[str, keras.Model]:
        """actor.keras gives the bounded action itself: an actor not bounded by construction is saved with a
        clip after it, which the load takes off (agents/deep/bounds.py)."""
        models = super()._networks_to_save(folder)
        models["actor"] = bounds.actor_to_save(self.actor, self._low, self._high, folder)
        return models

    @classmethod
    def _read_state(cls, folder: Path) -> dict[str, Any]:
        state = super()._read_state(folder)
        state["online"]["actor"] = bounds.loaded_actor(state["online"]["actor"], folder)
        return state

    def _extra_state(self) -> dict[str, np.ndarray]:
        return self._noise.state()

    def _set_extra_state(self, arrays: dict[str, np.ndarray]) -> None:
        self._noise.set_state(arrays)

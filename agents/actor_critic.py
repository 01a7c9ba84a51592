"""Advantage actor-critic (A2C) in Keras: a policy network (actor) and a state-value network (critic).

Setup builds the two small functional models (`build_actor`, `build_critic`), each with its own optimiser.
Training runs `n_envs` envs side by side for `n_steps` steps, then makes one update in which the critic's
TD error delta = r + gamma V(s') - V(s) (n-step / GAE form) drives both networks: the critic descends
delta^2 / 2, the actor ascends delta * log pi(a|s) (delta held constant) plus `entropy_coef` times the
policy's entropy. Prediction replays the actor in numpy (argmax of the logits, or the Gaussian mean).

Non-finite numbers are refused where they enter: observations and rewards are checked once per rollout
(the error names the env step), and the losses of every update are checked after it (they travel with the
new weights the agent reads anyway, so the check costs no extra synchronisation).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import keras
import numpy as np
import tensorflow as tf

from agents import config as cfg
from agents import keras_utils, saving
from agents.base import Agent
from agents.numpy_forward import NumpyForward
from agents.optim import apply_fused, make_optimizer, momentum_slots
from agents.policies import (
    categorical_entropy,
    categorical_log_prob,
    gaussian_entropy,
    gaussian_log_prob,
    sample_categorical,
    sample_gaussian,
)
from agents.returns import gae_advantages
from agents.rollout import Rollout, VectorRunner, merge_moments


@dataclass
class ActorCriticConfig:
    gamma: float = 0.99
    """Discount factor."""
    actor_learning_rate: float = 7e-4
    """Step size of the actor's optimiser."""
    critic_learning_rate: float = 7e-4
    """Step size of the critic's optimiser."""
    n_envs: int = 8
    """Envs stepped side by side (gymnasium.vector); one update sees n_envs * n_steps transitions."""
    n_steps: int = 5
    """Steps of every env between two updates; also the longest n-step return."""
    entropy_coef: float = 0.0
    """Weight of the policy's entropy in the actor's objective (keeps it exploring)."""
    learning_rate_decay_steps: int = 0
    """Both learning rates fall linearly over this many env steps (0: constant), A2C's usual schedule."""
    learning_rate_final_fraction: float = 0.1
    """Where the decay ends, as a fraction of the starting learning rates; they stay there afterwards."""
    gae_lambda: float = 1.0
    """GAE's lambda: 1.0 gives n-step returns, 0.0 one-step TD errors, in between trades bias for variance."""
    hidden: tuple[int, ...] = (64, 64)
    """Units of each hidden layer, actor and critic alike."""
    activation: str = "tanh"
    """Activation of the hidden layers (a Keras activation name)."""
    optimizer: Literal["rmsprop", "adam"] = "rmsprop"
    """Both networks' optimiser: RMSprop (rho 0.99, eps 1e-5, as A2C's paper and SB3) or Adam (eps 1e-5)."""
    max_grad_norm: float = 0.5
    """Each network's gradient is clipped to this global norm; 0 turns clipping off."""
    critic_loss: Literal["mse", "huber"] = "mse"
    """The critic's loss of delta: squared error / 2, or Huber (delta 1)."""
    normalize_advantages: bool = False
    """Standardise the advantages of each update before the actor uses them."""
    normalize_observations: bool = False
    """Box observations pass through a normalisation layer fed with running mean and variance."""
    reward_scale: float = 1.0
    """Rewards are multiplied by this for learning (episode returns are reported unscaled)."""
    log_std_init: float = 0.0
    """Initial log standard deviation of the Gaussian policy (Box actions)."""
    vectorization: Literal["sync", "native"] = "sync"
    """"sync": SyncVectorEnv, same-step autoreset; "native": the env's own vector implementation (e.g.
    CartPole's), next-step autoreset, whose reset steps are masked out of learning and step counts."""

    def check(self) -> None:
        name = "ActorCriticConfig"
        cfg.positive(name, actor_learning_rate=self.actor_learning_rate)
        cfg.positive(name, critic_learning_rate=self.critic_learning_rate, reward_scale=self.reward_scale)
        cfg.in_unit_interval(name, gamma=self.gamma, gae_lambda=self.gae_lambda)
        cfg.in_unit_interval(name, learning_rate_final_fraction=self.learning_rate_final_fraction)
        if self.learning_rate_decay_steps < 0:
            raise ValueError(f"{name}: learning_rate_decay_steps must be >= 0")
        for field in ("n_envs", "n_steps"):
            if getattr(self, field) <= 0:
                raise ValueError(f"{name}: {field} must be a positive integer, got {getattr(self, field)}")
        if self.entropy_coef < 0 or self.max_grad_norm < 0:
            raise ValueError(f"{name}: entropy_coef and max_grad_norm must be >= 0")
        if not self.hidden or any(units <= 0 for units in self.hidden):
            raise ValueError(f"{name}: hidden must be one or more positive layer sizes, got {self.hidden}")
        try:
            keras.activations.get(self.activation)
        except ValueError:
            raise ValueError(f"{name}: activation={self.activation!r} is not a Keras activation") from None


class ActorCritic(Agent):
    """A2C with separate actor and critic networks; Discrete or Box observations and actions."""

    Config = ActorCriticConfig

    @classmethod
    def check_spaces(cls, observation_space: gym.Space, action_space: gym.Space) -> None:
        if not isinstance(observation_space, (gym.spaces.Box, gym.spaces.Discrete)):
            raise ValueError(
                f"ActorCritic needs a Box or Discrete observation space, got {observation_space}"
            )
        if isinstance(action_space, gym.spaces.Box):
            if len(action_space.shape) != 1:
                raise ValueError(f"ActorCritic needs a one-dimensional Box action space, got {action_space}")
        elif not isinstance(action_space, gym.spaces.Discrete):
            raise ValueError(f"ActorCritic needs a Discrete or Box action space, got {action_space}")

    # ---- setup ----------------------------------------------------------------------------------------
    @property
    def discrete_actions(self) -> bool:
        return isinstance(self.action_space, gym.spaces.Discrete)

    def observation_input(self) -> tuple[keras.KerasTensor, keras.KerasTensor]:
        """The raw-observation input and its features: one-hot (Discrete), optionally normalised (Box)."""
        inputs, x = keras_utils.observation_input(self.observation_space)
        if self.config.normalize_observations and isinstance(self.observation_space, gym.spaces.Box):
            # Inference-mode batch norm without scale or shift is (x - mean) / sqrt(var + eps), with the
            # statistics as weights of the model: a built-in layer whose state is saved with it. The agent
            # writes its running statistics into it; trainable=False keeps Keras from ever updating it.
            norm = keras.layers.BatchNormalization(center=False, scale=False, epsilon=1e-8, name="obs_norm")
            norm.trainable = False
            x = norm(x)
        return inputs, x

    def _hidden(self, x: keras.KerasTensor) -> keras.KerasTensor:
        init = keras.initializers.Orthogonal(gain=np.sqrt(2.0))
        for i, units in enumerate(self.config.hidden):
            x = keras.layers.Dense(
                units, self.config.activation, kernel_initializer=init, name=f"hidden_{i}"
            )(x)
        return x

    def build_actor(self) -> keras.Model:
        """Raw observations -> action logits (Discrete) or the Gaussian mean (Box)."""
        inputs, x = self.observation_input()
        n_out = int(self.action_space.n) if self.discrete_actions else int(self.action_space.shape[0])
        small = keras.initializers.Orthogonal(gain=0.01)  # a near-uniform (or near-zero-mean) first policy
        name = "logits" if self.discrete_actions else "mean"
        out = keras.layers.Dense(n_out, kernel_initializer=small, name=name)(self._hidden(x))
        return keras.Model(inputs, out, name="actor")

    def build_critic(self) -> keras.Model:
        """Raw observations -> V(s), shape (batch, 1)."""
        inputs, x = self.observation_input()
        out = keras.layers.Dense(1, kernel_initializer=keras.initializers.Orthogonal(1.0), name="value")(
            self._hidden(x)
        )
        return keras.Model(inputs, out, name="critic")

    def _setup(self) -> None:
        keras_utils.seed_everything(self.seed)
        c = self.config
        self.actor = self.build_actor()
        self.critic = self.build_critic()
        self.log_std = None
        if not self.discrete_actions:
            shape = self.action_space.shape
            self.log_std = keras.Variable(np.full(shape, c.log_std_init, np.float32), name="log_std")
        obs_dim = int(np.prod(self.observation_space.shape)) if self.observation_space.shape else 1
        self.obs_stats = np.zeros((3, obs_dim))  # count (row 0, first column), mean, variance (float64)
        self.obs_stats[2] = 1.0
        self.runner = VectorRunner(self.env, c.n_envs, c.vectorization)
        self.rollout = Rollout(c.n_steps, c.n_envs, self.observation_space, self.action_space)
        self._build_training()

    def _build_training(self) -> None:
        """Optimisers, the traced update and the numpy actor, for the networks in `self.actor/critic`."""
        c = self.config

        self.actor_variables = list(self.actor.trainable_variables)
        if self.log_std is not None:
            self.actor_variables.append(self.log_std)
        self.actor_optimizer = make_optimizer(c.optimizer, c.actor_learning_rate)
        self.critic_optimizer = make_optimizer(c.optimizer, c.critic_learning_rate)
        self.actor_optimizer.build(self.actor_variables)
        self.critic_optimizer.build(self.critic.trainable_variables)
        self._scratch = momentum_slots([*self.actor_variables, *self.critic.trainable_variables])
        self._norm_layers = [
            layer
            for model in (self.actor, self.critic)
            for layer in model.layers
            if isinstance(layer, keras.layers.BatchNormalization) and layer.name.startswith("obs_norm")
        ]
        self._policy = NumpyForward(self.actor)
        self._log_std = None if self.log_std is None else self.log_std.numpy()
        self._losses = np.full(3, np.nan)
        self._update = tf.function(
            self._update_step, input_signature=self.rollout.signature(), autograph=False
        )
        self._update_graph: Any = None  # the concrete function, traced at the first update

    # ---- training -------------------------------------------------------------------------------------
    def _update_step(self, obs_pair, actions, flags, extras) -> tf.Tensor:
        """One A2C update from a rollout; returns [losses..., actor weights..., log_std] as one vector."""
        c = self.config
        obs, next_obs = obs_pair[0], obs_pair[1]
        rewards, terminated, done, mask = flags[0], flags[1], flags[2], flags[3]
        obs_stats, lr_scale = tf.reshape(extras[:-1], [2, -1]), extras[-1]
        self.actor_optimizer.learning_rate.assign(c.actor_learning_rate * lr_scale)
        self.critic_optimizer.learning_rate.assign(c.critic_learning_rate * lr_scale)
        for layer in self._norm_layers:
            layer.moving_mean.assign(obs_stats[0])
            layer.moving_variance.assign(obs_stats[1])
        shape = tf.shape(rewards)
        weight = tf.reshape(mask, [-1])
        weight = weight / tf.maximum(tf.reduce_sum(weight), 1.0)
        with tf.GradientTape() as critic_tape:
            values = tf.squeeze(self.critic(tf.concat([obs, next_obs], 0), training=True), -1)
            value, next_value = tf.split(values, 2)
            advantages = gae_advantages(
                rewards,
                tf.reshape(tf.stop_gradient(value), shape),
                tf.reshape(tf.stop_gradient(next_value), shape),
                terminated,
                done,
                c.gamma,
                c.gae_lambda,
                stack=tf.stack,
            )
            advantages = tf.reshape(advantages, [-1])
            returns = advantages + tf.stop_gradient(value)
            error = returns - value
            if c.critic_loss == "huber":
                per_step = tf.where(tf.abs(error) < 1.0, 0.5 * tf.square(error), tf.abs(error) - 0.5)
            else:
                per_step = 0.5 * tf.square(error)
            critic_loss = tf.reduce_sum(weight * per_step)
        if c.normalize_advantages:
            mean = tf.reduce_sum(weight * advantages)
            std = tf.sqrt(tf.reduce_sum(weight * tf.square(advantages - mean)))
            advantages = (advantages - mean) / (std + 1e-8)
        with tf.GradientTape() as actor_tape:
            out = self.actor(obs, training=True)
            if self.log_std is None:
                log_prob = categorical_log_prob(out, actions)
                entropy = tf.reduce_sum(weight * categorical_entropy(out))
            else:
                log_prob = gaussian_log_prob(out, self.log_std, actions)
                entropy = gaussian_entropy(self.log_std)
            actor_loss = -tf.reduce_sum(weight * advantages * log_prob) - c.entropy_coef * entropy
        for tape, loss, variables, optimizer in (
            (critic_tape, critic_loss, self.critic.trainable_variables, self.critic_optimizer),
            (actor_tape, actor_loss, self.actor_variables, self.actor_optimizer),
        ):
            grads = tape.gradient(loss, variables)
            if c.max_grad_norm > 0:
                grads, _ = tf.clip_by_global_norm(grads, c.max_grad_norm)
            apply_fused(optimizer, grads, variables, self._scratch)
        parts = [tf.stack([actor_loss, critic_loss, entropy])]
        parts += [tf.reshape(tf.cast(w, tf.float32), [-1]) for w in self.actor.weights]
        if self.log_std is not None:
            parts.append(self.log_std)
        return tf.concat(parts, 0)

    def _act_numpy(self, obs: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """Action indices (Discrete) or unclipped Gaussian samples (Box); greedy when rng is None."""
        out = self._policy(obs)
        if self.discrete_actions:
            return np.argmax(out, axis=-1) if rng is None else sample_categorical(out, rng)
        return out if rng is None else sample_gaussian(out, self._log_std, rng)

    def _env_actions(self, actions: np.ndarray) -> np.ndarray:
        space = self.action_space
        if self.discrete_actions:
            return actions.astype(np.int64) + space.start
        return np.clip(actions, space.low, space.high).astype(space.dtype)

    def _step(self) -> list[tuple[float, int]]:
        """One step of every env, stored at row t of the rollout; the update runs when the rollout is full."""
        if self.runner.obs is None:
            self.runner.reset(self._reset_seed())
            self.rollout.t = 0
        obs = self.runner.obs
        actions = self._act_numpy(obs, self.rng)
        step = self.runner.step(self._env_actions(actions))
        self.rollout.add(obs, actions, step, self.config.reward_scale)
        self.num_timesteps += step.n_real
        if self.rollout.full:
            self._learn_from_rollout()
        return step.finished

    def _learn_from_rollout(self) -> None:
        r = self.rollout
        bad = r.first_non_finite()
        if bad is not None:
            what, t = bad
            at = self.num_timesteps - (r.n_steps - t) * r.n_envs
            raise FloatingPointError(f"non-finite {what} from the env at step {at}: training stopped")
        if self._norm_layers:
            merge_moments(self.obs_stats, r.obs.reshape(-1, self.obs_stats.shape[1])[r.mask.reshape(-1) > 0])
        scale = self._learning_rate_scale()
        extras = np.concatenate([self.obs_stats[1], self.obs_stats[2], [scale]]).astype(np.float32)
        if self._update_graph is None:
            self._update_graph = self._update.get_concrete_function()
        # Calling the concrete function with tensors skips tf.function's argument matching (~0.4 ms a call).
        flat = self._update_graph(*(tf.constant(x) for x in (*r.tensors(), extras))).numpy()
        keras_utils.check_finite(self.num_timesteps, loss=flat[:3])
        self._losses = flat[:3]
        self._policy.set_flat(flat[3 : len(flat) - (0 if self._log_std is None else self._log_std.size)])
        if self._log_std is not None:
            self._log_std = flat[-self._log_std.size :]
        r.t = 0

    def _learning_rate_scale(self) -> float:
        c = self.config
        if c.learning_rate_decay_steps == 0:
            return 1.0
        progress = min(1.0, self.num_timesteps / c.learning_rate_decay_steps)
        return 1.0 - (1.0 - c.learning_rate_final_fraction) * progress

    def train_metrics(self) -> dict[str, float]:
        """Losses of the last update (NaN before the first)."""
        actor_loss, critic_loss, entropy = (float(x) for x in self._losses)
        return {"actor_loss": actor_loss, "critic_loss": critic_loss, "entropy": entropy}

    # ---- prediction -----------------------------------------------------------------------------------
    def _act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        return self._env_actions(self._act_numpy(obs, None if deterministic else self.predict_rng))

    # ---- saving ---------------------------------------------------------------------------------------
    def _save(self, folder: Path) -> None:
        self.actor.save(folder / "actor.keras")
        self.critic.save(folder / "critic.keras")
        np.savez(
            folder / "optimizers.npz",
            **keras_utils.optimizer_arrays("actor", self.actor_optimizer),
            **keras_utils.optimizer_arrays("critic", self.critic_optimizer),
        )
        state = {"obs_stats": self.obs_stats}
        if self.log_std is not None:
            state["log_std"] = self.log_std.numpy()
        np.savez(folder / "state.npz", **state)

    @classmethod
    def _read_state(cls, folder: Path) -> dict[str, Any]:
        return {
            "actor": keras_utils.load_model(folder / "actor.keras"),
            "critic": keras_utils.load_model(folder / "critic.keras"),
            "optimizers": saving.load_npz(folder / "optimizers.npz"),
            "state": saving.load_npz(folder / "state.npz", ("obs_stats",)),
        }

    def _set_state(self, state: dict[str, Any]) -> None:
        """Adopt the saved networks (a subclass's architecture comes back as saved), then their optimisers."""
        extra = state["state"]
        if extra["obs_stats"].shape != self.obs_stats.shape:
            raise ValueError(f"state.npz: obs_stats has shape {extra['obs_stats'].shape}")
        self.obs_stats = extra["obs_stats"].astype(np.float64)
        if self.log_std is not None:
            if "log_std" not in extra or extra["log_std"].shape != tuple(self.log_std.shape):
                raise ValueError("state.npz lacks a log_std of the action space's shape")
            self.log_std.assign(extra["log_std"])
        for new, old in ((state["actor"], self.actor), (state["critic"], self.critic)):
            if len(new.outputs) != 1 or tuple(new.outputs[0].shape) != tuple(old.outputs[0].shape):
                raise ValueError(f"the saved {old.name} gives outputs of the wrong shape for this env")
        self.actor, self.critic = state["actor"], state["critic"]
        self._build_training()
        arrays = state["optimizers"]
        keras_utils.set_optimizer_arrays("actor", self.actor_optimizer, self.actor_variables, arrays)
        keras_utils.set_optimizer_arrays(
            "critic", self.critic_optimizer, self.critic.trainable_variables, arrays
        )

"""Advantage actor-critic (A2C) in Keras: a policy network (actor) and a state-value network (critic).

Setup builds the two small functional models (`build_actor`, `build_critic`), each with its own optimiser.
Training runs `n_envs` envs side by side for `n_steps` steps, then makes one update in which the critic's
TD error delta = r + gamma V(s') - V(s) (n-step / GAE form) drives both networks: the critic descends
delta^2 / 2, the actor ascends delta * log pi(a|s) (delta held constant) plus `entropy_coef` times the
policy's entropy. Prediction runs the actor (argmax of the logits, or the Gaussian mean). Non-finite numbers
are refused where they enter: observations and rewards once per rollout (the error names the env step), the
losses after every update.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import keras
import numpy as np
import tensorflow as tf

from agents import env_checks, saving
from agents.base import Agent
from agents.deep import bounds, graph_calls, model_files, networks, normalization
from agents.deep.actor_critic_config import ActorCriticConfig
from agents.deep.fast_forward import FastForward
from agents.deep.normalization import ReturnNormalizer, RunningMoments, normalize_observations
from agents.deep.policies import (
    categorical_entropy,
    categorical_log_prob,
    gaussian_entropy,
    gaussian_log_prob,
    gsde_log_std,
    gsde_noise,
    sample_categorical,
    sample_gaussian,
    sample_gsde_matrices,
)
from agents.deep.returns import gae_advantages
from agents.deep.rollout import Rollout, VectorRunner


class ActorCritic(Agent):
    """A2C with separate actor and critic networks; Discrete or Box observations and actions."""

    Config = ActorCriticConfig
    retired_hyperparameters: ClassVar[dict[str, Any]] = {"vectorization": "sync"}  # 0.1's next-step autoreset
    max_seed = networks.MAX_SEED  # Keras's limit
    actor, critic = model_files.Network(), model_files.Network()

    @classmethod
    def check_spaces(cls, observation_space: gym.Space, action_space: gym.Space) -> None:
        for what, space in (("observation", observation_space), ("action", action_space)):
            env_checks.check_space(cls.__name__, what, space, gym.spaces.Box, gym.spaces.Discrete)
        if isinstance(action_space, gym.spaces.Box) and len(action_space.shape) != 1:
            raise ValueError(f"{cls.__name__} needs a one-dimensional Box action space, got {action_space}")

    # ---- setup ----------------------------------------------------------------------------------------
    @property
    def discrete_actions(self) -> bool:
        return isinstance(self.action_space, gym.spaces.Discrete)

    def observation_input(self) -> tuple[keras.KerasTensor, keras.KerasTensor]:
        """The raw-observation input and its features: one-hot (Discrete), optionally normalised (Box)."""
        inputs, x = networks.observation_input(self.observation_space)
        if self.config.normalize_observations and isinstance(self.observation_space, gym.spaces.Box):
            x = normalize_observations(x)
        return inputs, x

    def build_actor(self) -> keras.Model:
        """Raw observations -> action logits (Discrete) or the Gaussian mean (Box)."""
        c = self.config
        inputs, x = self.observation_input()
        x = networks.mlp(x, c.hidden, c.activation, gain=np.sqrt(2.0), torch_init=not c.ortho_init)
        n_out = int(self.action_space.n) if self.discrete_actions else int(self.action_space.shape[0])
        # A small last layer: the first policy is near-uniform (or its mean near zero).
        name = "logits" if self.discrete_actions else "mean"
        out = networks.dense_on(x, n_out, gain=0.01, name=name, torch_init=not c.ortho_init, dtype="float32")
        return keras.Model(inputs, out, name="actor")

    def build_critic(self) -> keras.Model:
        """Raw observations -> V(s), shape (batch, 1)."""
        c = self.config
        inputs, x = self.observation_input()
        x = networks.mlp(x, c.hidden, c.activation, gain=np.sqrt(2.0), torch_init=not c.ortho_init)
        value = networks.dense_on(x, 1, gain=1.0, name="value", torch_init=not c.ortho_init, dtype="float32")
        return keras.Model(inputs, value, name="critic")

    def _setup(self) -> None:
        networks.seed_everything(self.seed)
        c = self.config
        self.actor, self.critic = self.build_actor(), self.build_critic()
        self.log_std, self._exploration = None, None
        if c.use_sde and self.discrete_actions:
            raise ValueError(f"use_sde needs a Box action space, got {self.action_space}")
        if not self.discrete_actions:
            shape = self.action_space.shape
            if c.use_sde:  # one row per feature of gSDE's f(s)
                shape = (int(networks.with_last_features(self.actor).outputs[0].shape[-1]), *shape)
            self.log_std = keras.Variable(np.full(shape, c.log_std_init, np.float32), name="log_std")
        self.obs_moments = RunningMoments(int(np.prod(self.observation_space.shape)))  # Discrete's (): 1
        self.reward_normalizer = ReturnNormalizer(c.n_envs, c.gamma) if c.normalize_rewards else None
        self.runner = VectorRunner(self.env, c.n_envs)
        self.rollout = Rollout(c.n_steps, c.n_envs, self.observation_space, self.action_space)
        self._compile()

    @property
    def actor_variables(self) -> list[Any]:  # read when the update is traced: a layer frozen before stays so
        return [*self.actor.trainable_variables, *([] if self.log_std is None else [self.log_std])]

    def _weights(self) -> list[Any]:  # all the optimisers could be built on, in order (a save records places)
        return [*self.actor.weights, *self.critic.weights, *([] if self.log_std is None else [self.log_std])]

    def _compile(self, saved: dict[str, np.ndarray] | None = None) -> None:
        """Optimisers (with a save's state), the traced update and the fast actor, for `self.actor/critic`."""
        c = self.config
        self._check_outputs()
        clip = None if c.clip_jointly else c.max_grad_norm or None  # joint clipping is in _update_step
        eps = c.optimizer_epsilon
        if c.optimizer == "adam":
            make = lambda lr: keras.optimizers.Adam(lr, epsilon=eps, global_clipnorm=clip)  # noqa: E731
        else:  # A2C's paper and Stable-Baselines3: RMSprop, rho 0.99
            make = lambda lr: keras.optimizers.RMSprop(lr, rho=0.99, epsilon=eps, global_clipnorm=clip)  # noqa: E731
        w = self._weights()  # a save's optimiser state goes back onto the weights it was built on
        for net, variables in (("actor", self.actor_variables), ("critic", self.critic.trainable_variables)):
            setattr(self, f"{net}_optimizer", make(getattr(c, f"{net}_learning_rate")))
            model_files.set_optimizer_arrays(net, getattr(self, f"{net}_optimizer"), variables, saved, w)
        self._policy = FastForward(self.actor, self.observation_space)
        if c.use_sde:
            self._actor_with_features = networks.with_last_features(self.actor)
            features = keras.Model(self._actor_with_features.inputs[0], self._actor_with_features.outputs[0])
            self._features = FastForward(features, self.observation_space, trained_by=self.actor)
        self._log_std = None if self.log_std is None else self.log_std.numpy()
        self._losses = {"actor_loss": np.nan, "critic_loss": np.nan, "entropy": np.nan}
        r = self.rollout
        grid = (r.n_steps, r.n_envs)
        obs_spec = tf.TensorSpec((*grid, *r.obs_shape), tf.as_dtype(r.obs_dtype))
        flag_spec = tf.TensorSpec(grid, tf.float32)
        action_spec = tf.TensorSpec((*grid, *r.action_shape), tf.as_dtype(r.action_dtype))
        # _update_step's arguments: obs, next_obs, actions, rewards, terminated, done
        self._signature = [obs_spec, obs_spec, action_spec, flag_spec, flag_spec, flag_spec]
        self._update = tf.function(self._update_step, input_signature=self._signature, autograph=False)
        optimizers = [self.actor_optimizer, self.critic_optimizer]  # traced at the first update
        self._update_graph, self._retrace = None, model_files.Retrace([self.actor, self.critic], optimizers)

    def _check_outputs(self) -> None:
        n_out = int(self.action_space.n) if self.discrete_actions else int(self.action_space.shape[0])
        for what, model, shape in (("actor", self.actor, (n_out,)), ("critic", self.critic, (1,))):
            logits = what == "actor" and self.discrete_actions
            networks.check_model(model, what, 1, self.observation_space, logits, output=shape)
            if self.config.normalize_observations and isinstance(self.observation_space, gym.spaces.Box):
                normalization.check_normalizes(model, what)

    # ---- training -------------------------------------------------------------------------------------
    def _update_step(self, obs, next_obs, actions, rewards, terminated, done) -> dict[str, Any]:
        """One A2C update from a rollout (time-major: n_steps x n_envs); losses and the new actor weights."""
        c = self.config
        if c.learning_rate_decay_steps:  # linear in env steps, counted to the end of this rollout
            steps = tf.cast((self.critic_optimizer.iterations + 1) * (c.n_steps * c.n_envs), tf.float32)
            progress = tf.minimum(1.0, steps / c.learning_rate_decay_steps)
            fraction = 1.0 - (1.0 - c.learning_rate_final_fraction) * progress
            self.actor_optimizer.learning_rate.assign(c.actor_learning_rate * fraction)
            self.critic_optimizer.learning_rate.assign(c.critic_learning_rate * fraction)
        grid = rewards.shape  # static: the signature fixes every shape, so no shape ops are traced
        flat_obs = tf.reshape(obs, (-1, *obs.shape[2:]))
        flat_next_obs = tf.reshape(next_obs, flat_obs.shape)
        flat_actions = tf.reshape(actions, (-1, *actions.shape[2:]))

        with tf.GradientTape() as critic_tape:
            # One critic call on both halves: the graph's op count, not its arithmetic, is an update's cost.
            both = tf.concat([flat_obs, flat_next_obs], 0)
            value, next_value = tf.split(tf.squeeze(self.critic(both, training=True), -1), 2)
            held = value  # V(s) of the advantages: a Dropout/BatchNorm critic's as it acts, as SB3's
            if model_files.acts_otherwise_in_training(self.critic):
                held, next_value = tf.split(tf.squeeze(self.critic(both, training=False), -1), 2)
            advantages = gae_advantages(
                rewards,
                tf.reshape(tf.stop_gradient(held), grid),
                tf.reshape(tf.stop_gradient(next_value), grid),
                terminated,
                done,
                c.gamma,
                c.gae_lambda,
                stack=tf.stack,
                unstack=tf.unstack,
            )
            advantages = tf.reshape(advantages, [-1])
            returns = advantages + tf.stop_gradient(held)
            error = returns - value
            per_step = 0.5 * tf.square(error)
            if c.critic_loss == "huber":
                per_step = tf.where(tf.abs(error) < 1.0, per_step, tf.abs(error) - 0.5)
            critic_loss = tf.reduce_mean(per_step) + networks.penalty(self.critic)
        critic_grads = critic_tape.gradient(critic_loss, self.critic.trainable_variables)

        if c.normalize_advantages and grid[0] * grid[1] > 1:  # SB3: not for one row; its std is unbiased
            mean, variance = tf.nn.moments(advantages, axes=[0])
            advantages = (advantages - mean) / (tf.sqrt(variance * (1 + 1 / (grid[0] * grid[1] - 1))) + 1e-8)
        with tf.GradientTape() as actor_tape:
            if c.use_sde:  # the noise's scale follows f(s), held constant (SB3's learn_features=False)
                features, out = self._actor_with_features(flat_obs, training=True)
                log_std = gsde_log_std(tf.stop_gradient(features), self.log_std)
            else:
                out, log_std = self.actor(flat_obs, training=True), self.log_std
            if log_std is None:
                log_prob = categorical_log_prob(out, flat_actions)
                entropy = tf.reduce_mean(categorical_entropy(out))
            else:
                log_prob = gaussian_log_prob(out, log_std, flat_actions)
                entropy = tf.reduce_mean(gaussian_entropy(log_std))
            actor_loss = -tf.reduce_mean(advantages * log_prob) - c.entropy_coef * entropy
            actor_loss += networks.penalty(self.actor)  # regularisers, as Keras's fit adds them
        actor_variables = self.actor_variables
        actor_grads = actor_tape.gradient(actor_loss, actor_variables)

        if c.clip_jointly:  # SB3's one optimiser: one norm over both networks' gradients
            critic_grads = [g * (2.0 * c.value_coef) for g in critic_grads]
            if c.max_grad_norm:
                both, _ = tf.clip_by_global_norm(actor_grads + critic_grads, c.max_grad_norm)
                actor_grads, critic_grads = both[: len(actor_grads)], both[len(actor_grads) :]
        networks.apply_gradients(self.critic_optimizer, critic_grads, self.critic.trainable_variables)
        networks.apply_gradients(self.actor_optimizer, actor_grads, actor_variables)

        return {
            "actor_loss": actor_loss,
            "critic_loss": critic_loss,
            "entropy": entropy,
            # The new weights as outputs: reading them back as variables costs ~40 us each.
            "actor_weights": [tf.identity(w) for w in self.actor.weights],
            "log_std": tf.identity(self.log_std) if self.log_std is not None else tf.zeros(0),
        }

    def _act_numpy(
        self, obs: np.ndarray, rng: np.random.Generator | None, exploration: np.ndarray | None = None
    ) -> np.ndarray:
        """Action indices (Discrete) or unclipped Gaussian samples (Box); greedy when rng is None. gSDE adds
        theta^T f(s) with the given exploration matrices (training's), else fresh ones for every row."""
        out = self._policy(obs)
        if self.discrete_actions:
            return np.argmax(out, axis=-1) if rng is None else sample_categorical(out, rng)
        if rng is None or not self.config.use_sde:
            return out if rng is None else sample_gaussian(out, self._log_std, rng)
        theta = sample_gsde_matrices(self._log_std, len(obs), rng) if exploration is None else exploration
        return out + gsde_noise(self._features(obs), theta)

    def _env_actions(self, actions: np.ndarray) -> np.ndarray:
        if self.discrete_actions:
            return actions.astype(np.int64) + self.action_space.start
        return bounds.in_space(actions, self.action_space)  # an integer Box's: the nearest whole actions

    def _step(self) -> list[tuple[float, int]]:
        """One step of every env, stored at row t of the rollout; the update runs when the rollout is full."""
        if self.runner.obs is None:
            self.runner.reset(self._reset_seed())
            self.rollout.t = 0
            if self.reward_normalizer is not None:
                self.reward_normalizer.restart()
        obs = self.runner.obs
        c = self.config
        every = c.sde_sample_freq if c.sde_sample_freq > 0 else c.n_steps  # n_steps: at each rollout's start
        if c.use_sde and self.rollout.t % every == 0:
            self._exploration = sample_gsde_matrices(self._log_std, c.n_envs, self.rng)
        actions = self._act_numpy(obs, self.rng, self._exploration)
        step = self.runner.step(self._env_actions(actions))
        if self.reward_normalizer is not None:  # what the update learns from; episode returns stay raw
            step.rewards = self.reward_normalizer(step.rewards, step.done)
        self.rollout.add(obs, actions, step, c.reward_scale)
        self.num_timesteps += c.n_envs
        if self.rollout.full:
            self._learn_from_rollout()
        return step.finished

    def _take_env(self, env: gym.Env) -> None:  # `agent.env = other`: n_envs copies of it from now on
        super()._take_env(env)
        self.runner = VectorRunner(env, self.config.n_envs)

    def _after_learn(self) -> None:  # a learn() ending inside a rollout: its rows are checked now
        self.rollout.refuse_non_finite(self.num_timesteps)

    def _learn_from_rollout(self) -> None:
        r = self.rollout
        r.refuse_non_finite(self.num_timesteps)
        if self._retrace.stale(self._learn_calls):  # a layer frozen since the last learn(): traced anew
            self._update = tf.function(self._update_step, input_signature=self._signature, autograph=False)
            self._update_graph = None
        if self._update_graph is None:  # called bare, no Grappler: agents/deep/graph_calls.py
            self._update_graph = graph_calls.without_grappler(self._update.get_concrete_function())
        batch = (r.obs, r.next_obs, r.actions, r.rewards, r.terminated, r.done)
        result = self._update_graph(*(tf.constant(x) for x in batch))
        self._losses = {k: float(result[k]) for k in ("critic_loss", "actor_loss", "entropy")}
        networks.check_finite(self.num_timesteps, **self._losses)
        if self.log_std is not None:
            self._log_std = result["log_std"].numpy()
        if self.config.normalize_observations and isinstance(self.observation_space, gym.spaces.Box):
            self.obs_moments.update(r.obs)  # after the update: see agents/deep/normalization.py
            self.obs_moments.write_into([self.actor, self.critic])
            self._policy.refresh()
        else:
            self._policy.refresh([w.numpy() for w in result["actor_weights"]])
        if self.config.use_sde:
            self._features.refresh()
        r.t = 0

    def train_metrics(self) -> dict[str, float]:  # the last update's losses (NaN before the first)
        return dict(self._losses)

    # ---- prediction -----------------------------------------------------------------------------------
    def _act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        return self._env_actions(self._act_numpy(obs, None if deterministic else self.predict_rng))

    # ---- saving ---------------------------------------------------------------------------------------
    def _save(self, folder: Path) -> None:
        model_files.save_models({"actor": self.actor, "critic": self.critic}, folder)
        np.savez(
            folder / "optimizers.npz",
            **model_files.optimizer_arrays("actor", self.actor_optimizer, self._weights()),
            **model_files.optimizer_arrays("critic", self.critic_optimizer, self._weights()),
        )
        state = self.obs_moments.arrays()
        if self.reward_normalizer is not None:
            state.update(self.reward_normalizer.moments.arrays())
        if self.log_std is not None:
            state["log_std"] = self.log_std.numpy()
        np.savez(folder / "state.npz", **state)

    @classmethod
    def _read_state(cls, folder: Path) -> dict[str, Any]:
        state = saving.load_npz(folder / "state.npz")
        if "obs_stats" in state:  # format 1 (version 0.1): count, mean, variance as the rows of one array
            stats = state.pop("obs_stats")
            state.update(obs_count=stats[0, 0], obs_mean=stats[1], obs_var=stats[2])
        if "obs_mean" not in state:
            raise ValueError(f"{folder}/state.npz lacks the observation statistics")
        models = model_files.load_models(folder, ("actor", "critic"))
        return {**models, "optimizers": saving.load_npz(folder / "optimizers.npz"), "state": state}

    def _set_state(self, state: dict[str, Any]) -> None:
        """Adopt the saved networks (a subclass's architecture comes back as saved), then their optimisers."""
        extra = state["state"]
        self.obs_moments.set_arrays(extra)
        if self.reward_normalizer is not None:
            self.reward_normalizer.moments.set_arrays(extra)
        if self.log_std is not None:
            if "log_std" not in extra or extra["log_std"].shape != tuple(self.log_std.shape):
                raise ValueError("state.npz lacks a log_std of the action space's shape")
            self.log_std.assign(extra["log_std"])
        model_files.install(self, actor=state["actor"], critic=state["critic"])
        self._compile(state["optimizers"])

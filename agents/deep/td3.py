"""TD3 (Fujimoto et al. 2018): DDPG with the three fixes for its overestimated Q values.

1. Twin critics: both regress towards one target that takes the smaller of the two target critics' values.
2. Target policy smoothing: the target action is mu'(s') plus clipped Gaussian noise, so the target does not
   exploit a narrow peak of Q.
3. Delayed policy updates: the actor and all target networks move once every `policy_delay` critic updates
   (counted over the whole run, by the critics' optimiser, as SB3 counts them).
Everything else (acting, noise, replay, saving) is DDPG's (agents/deep/ddpg.py). The smoothing noise of a
block of updates is drawn in numpy from the agent's generator and passed in, so a resumed run is exact.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import keras
import numpy as np
import tensorflow as tf

from agents import config as cfg
from agents.deep import graph_calls, model_files, networks
from agents.deep.ddpg import DDPG, DDPGConfig
from agents.replay import Batch


@dataclass
class TD3Config(DDPGConfig):
    policy_delay: int = 2
    """Critic updates per actor (and target) update."""
    target_policy_noise: float = 0.2
    """Standard deviation of the target action's smoothing noise, relative to half the action range."""
    target_noise_clip: float = 0.5
    """The smoothing noise is clipped to +- this (relative to half the action range)."""

    def check(self, name: str) -> None:
        """Raise ValueError naming the agent (`name`) and the first value out of range."""
        super().check(name)
        cfg.positive(name, policy_delay=self.policy_delay)
        cfg.non_negative(name, target_policy_noise=self.target_policy_noise)
        cfg.non_negative(name, target_noise_clip=self.target_noise_clip)


class TD3(DDPG):
    """Twin Delayed DDPG; `.critic` is the first twin (the one the actor climbs), `.critics` lists both."""

    Config = TD3Config
    networks: ClassVar[dict[str, str]] = {
        "actor": "build_actor",
        "critic": "build_critic",
        "critic_2": "build_critic",
    }
    critic_2 = model_files.Network()

    @property
    def critics(self) -> list[keras.Model]:
        return [self.critic, self.critic_2]

    def _check_networks(self) -> None:
        """DDPG's checks, and twins that differ: twins that start alike get the same gradients and stay alike,
        so the smaller of their two values checks nothing (TD3 would silently be DDPG)."""
        super()._check_networks()
        first, second = self.critic.weights, self.critic_2.weights  # frozen too: twins fixed apart differ
        shared = {id(v) for v in first} & {id(v) for v in second}  # an encoder both use, say
        own = [[v for v in twin if id(v) not in shared] for twin in (first, second)]
        if len(own[0]) == len(own[1]) and all(
            tuple(a.shape) == tuple(b.shape) and np.array_equal(a.numpy(), b.numpy())
            for a, b in zip(*own, strict=True)
        ):
            raise ValueError(
                "TD3's twin critics start with identical weights: build_critic must draw new ones at each "
                "call (a seeded initializer, or one initializer instance used again, repeats its values in "
                "Keras 3): give its layers initializers by name ('glorot_uniform') or a new unseeded "
                "instance per layer"
            )

    def _compile(self) -> None:
        c = self.config
        smoothing = tf.TensorSpec((c.gradient_steps, c.batch_size, *self.action_space.shape), tf.float32)
        if not hasattr(self, "_actor_loss"):  # kept when the update is made anew (a layer frozen since)
            self._actor_loss = tf.Variable(0.0, trainable=False, name="actor_loss")
        self._update = tf.function(self._update_step, input_signature=[*self._batch_signature(), smoothing])
        self._run_update = graph_calls.concrete(self._update)

    # ---- training -------------------------------------------------------------------------------------
    def td_targets(
        self,
        rewards: tf.Tensor,
        next_obs: tf.Tensor,
        terminated: tf.Tensor,
        smoothing: tf.Tensor | None = None,
    ) -> tf.Tensor:
        """y = r + gamma (1 - terminated) min(Q'_1(s', a'), Q'_2(s', a')), a' = mu'(s') + clipped noise.

        `smoothing` is standard normal noise of the actions' shape (None: no smoothing); it is scaled by
        `target_policy_noise`, clipped to `target_noise_clip`, both relative to half the action range, and
        the noisy action is clipped to the bounds. Only termination stops the bootstrap, never truncation.
        """
        c = self.config
        next_obs = tf.convert_to_tensor(next_obs)  # (a no-op in the traced update; numpy when called eagerly)
        target_actor = self.target_networks["actor"]
        target_critic_1, target_critic_2 = self.target_networks["critic"], self.target_networks["critic_2"]
        next_actions = target_actor(next_obs, training=False)
        if smoothing is not None:
            noise = tf.clip_by_value(
                c.target_policy_noise * smoothing, -c.target_noise_clip, c.target_noise_clip
            )
            next_actions = tf.clip_by_value(next_actions + self._half_range * noise, self._low, self._high)
        next_q_1 = target_critic_1([next_obs, next_actions], training=False)[:, 0]
        next_q_2 = target_critic_2([next_obs, next_actions], training=False)[:, 0]
        return rewards + c.gamma * (1.0 - terminated) * tf.minimum(next_q_1, next_q_2)

    def _update_step(self, obs, actions, rewards, next_obs, terminated, smoothing) -> dict[str, Any]:
        """`gradient_steps` critic updates and every `policy_delay`-th an actor and target update.

        Returns the mean critic loss of the block, the mean actor loss of its actor updates (a block with
        none repeats the previous block's), the weights' norm (NaN weights can hide behind a fused
        MatMul+ReLU) and the actor's weights for the numpy copy that acts.
        """
        c = self.config
        actor, critic_1, critic_2 = self.actor, self.critic, self.critic_2
        actor_optimizer = self.optimizers["actor_optimizer"][0]
        critic_optimizer, critic_variables = self.optimizers["critic_optimizer"][0], self.critic_variables
        critic_loss_sum, actor_loss_sum, actor_updates = tf.constant(0.0), tf.constant(0.0), tf.constant(0.0)
        for i in tf.range(c.gradient_steps):
            y = self.td_targets(rewards[i], next_obs[i], terminated[i], smoothing[i])
            with tf.GradientTape() as tape:
                q_1 = critic_1([obs[i], actions[i]], training=True)[:, 0]
                q_2 = critic_2([obs[i], actions[i]], training=True)[:, 0]
                critic_loss = tf.reduce_mean(tf.square(y - q_1)) + tf.reduce_mean(tf.square(y - q_2))
                critic_loss += networks.penalty(critic_1) + networks.penalty(critic_2)
            grads = tape.gradient(critic_loss, critic_variables)
            networks.apply_gradients(critic_optimizer, grads, critic_variables)
            critic_loss_sum += critic_loss

            if critic_optimizer.iterations % c.policy_delay == 0:
                with tf.GradientTape() as tape:
                    q_of_policy = critic_1([obs[i], actor(obs[i], training=True)], training=False)
                    actor_loss = -tf.reduce_mean(q_of_policy) + networks.penalty(actor)
                grads = tape.gradient(actor_loss, actor.trainable_variables)
                networks.apply_gradients(actor_optimizer, grads, actor.trainable_variables)
                self._update_targets()
                actor_loss_sum += actor_loss
                actor_updates += 1.0
        if actor_updates > 0:
            self._actor_loss.assign(actor_loss_sum / actor_updates)
        return {
            "critic_loss": critic_loss_sum / c.gradient_steps,
            "actor_loss": tf.identity(self._actor_loss),
            "weight_norm": tf.linalg.global_norm([*actor.trainable_variables, *critic_variables]),
            "acting_weights": [tf.identity(w) for w in actor.weights],
        }

    def _update_block(self, batch: Batch) -> dict[str, Any]:
        c = self.config
        shape = (c.gradient_steps, c.batch_size, *self.action_space.shape)
        smoothing = self.rng.standard_normal(shape, dtype=np.float32)
        return self._run_update(*batch, smoothing)

    def _extra_state(self) -> dict[str, np.ndarray]:
        """DDPG's, and the last actor loss: a block with no actor update reports it again, so a loaded agent
        would otherwise log 0 until its next one."""
        return {**super()._extra_state(), "actor_loss": np.asarray(self._actor_loss.numpy(), np.float32)}

    def _set_extra_state(self, arrays: dict[str, np.ndarray]) -> None:
        super()._set_extra_state(arrays)
        if "actor_loss" in arrays:  # saves before 2026-12-25 do not hold it
            self._actor_loss.assign(float(arrays["actor_loss"]))

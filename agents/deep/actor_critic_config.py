"""ActorCritic's hyperparameters: one documented field each (`help(ActorCritic.Config)`), checked on build."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from agents import config as cfg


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
    ortho_init: bool = True
    """Orthogonal initial weights (gain sqrt 2, 0.01 for the policy's head, 1 for the value's), zero biases,
    as SB3's default; False: PyTorch's default Linear init, as SB3 with ortho_init=False."""
    optimizer: Literal["rmsprop", "adam"] = "rmsprop"
    """Both networks' optimiser: RMSprop (rho 0.99, eps 1e-5, as A2C's paper and SB3) or Adam (eps 1e-5)."""
    optimizer_epsilon: float = 1e-5
    """The optimisers' epsilon. Keras' RMSprop adds it inside the square root (sqrt(v + eps)), PyTorch's
    outside (sqrt(v) + eps): SB3's RMSprop eps of 1e-5 is about 1e-10 here. Adam adds it outside in both."""
    max_grad_norm: float = 0.5
    """Each network's gradient is clipped to this global norm; 0 turns clipping off."""
    clip_jointly: bool = False
    """Clip the actor's and the critic's gradients by one global norm over both, as SB3's single optimiser
    does: a large critic gradient then shrinks the actor's step too. False: each network clips its own."""
    value_coef: float = 0.5
    """With clip_jointly: the critic's gradient is scaled by 2 * value_coef, as SB3's vf_coef weights its
    value loss (SB3's is the mean squared error, ours half of it): 0.5 leaves it as it is."""
    critic_loss: Literal["mse", "huber"] = "mse"
    """The critic's loss of delta: squared error / 2, or Huber (delta 1)."""
    normalize_advantages: bool = False
    """Standardise the advantages of each update before the actor uses them (mean 0, SB3's unbiased std)."""
    normalize_observations: bool = False
    """Box observations are normalised inside both models by running mean and variance, clipped to +-10."""
    normalize_rewards: bool = False
    """Rewards are divided by the running std of each env's discounted return (gamma), clipped to +-10, as
    SB3's VecNormalize(norm_reward=True) does; applied before reward_scale. Episode returns stay raw."""
    reward_scale: float = 1.0
    """Rewards are multiplied by this for learning (episode returns are reported unscaled)."""
    log_std_init: float = 0.0
    """Initial log standard deviation of the Gaussian policy (Box actions)."""
    use_sde: bool = False
    """gSDE (Raffin et al. 2022, SB3's use_sde; Box actions): the noise is theta^T f(s), linear in the
    features f(s) the actor's last layer maps to the mean, theta ~ N(0, exp(log_std)^2) per env, redrawn every
    sde_sample_freq steps: exploration smooth in time and in the state. log_std then has one entry per
    (feature, action dim), from log_std_init. The actor still gives the mean, and the greedy action."""
    sde_sample_freq: int = -1
    """With use_sde: steps of each env between two draws of the exploration matrices; -1: once per rollout."""

    def check(self, name: str) -> None:
        """Raise ValueError naming the agent (`name`) and the first value out of range."""
        cfg.positive(name, actor_learning_rate=self.actor_learning_rate)
        cfg.positive(name, critic_learning_rate=self.critic_learning_rate, reward_scale=self.reward_scale)
        cfg.in_unit_interval(name, gamma=self.gamma, gae_lambda=self.gae_lambda)
        cfg.in_unit_interval(name, learning_rate_final_fraction=self.learning_rate_final_fraction)
        cfg.non_negative(name, learning_rate_decay_steps=self.learning_rate_decay_steps)
        cfg.positive(name, n_envs=self.n_envs, n_steps=self.n_steps)
        cfg.non_negative(name, entropy_coef=self.entropy_coef, max_grad_norm=self.max_grad_norm)
        cfg.positive(name, optimizer_epsilon=self.optimizer_epsilon, value_coef=self.value_coef)
        if self.sde_sample_freq == 0 or self.sde_sample_freq < -1:
            raise ValueError(f"{name}: sde_sample_freq must be -1 or > 0, got {self.sde_sample_freq}")
        cfg.layer_sizes(name, self.hidden)
        cfg.activation(name, self.activation)

"""A2C's update recomputed by hand in numpy from the rollout it learned from (found missing by mutation
testing): GAE with termination and truncation, the critic's loss, advantage normalisation, log-probabilities
and the entropy bonus, for softmax and Gaussian policies."""

from __future__ import annotations

import math

import gymnasium as gym
import keras
import numpy as np
import pytest

from agents import ActorCritic


class Counter(gym.Env):
    """obs = [episode number, step] / 10; odd episodes terminate after 3 steps, even ones are truncated
    after 5; the reward is 1 plus the first action component (so it depends on what the actor did)."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)

    def __init__(self, action_space: gym.Space) -> None:
        self.action_space = action_space
        self.episode = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.episode += 1
        self.t = 0
        return np.array([self.episode, 0], np.float32) / 10, {}

    def step(self, action: np.ndarray | int) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        odd = self.episode % 2 == 1
        terminated, truncated = odd and self.t == 3, (not odd) and self.t == 5
        reward = 1.0 + float(np.ravel(action)[0])
        return np.array([self.episode, self.t], np.float32) / 10, reward, terminated, truncated, {}


def frozen(model: keras.Model) -> keras.Model:
    """A copy of the model with its current weights (the weights the update starts from)."""
    copy = keras.models.clone_model(model)
    copy.set_weights(model.get_weights())
    return copy


def gae(
    rewards: np.ndarray,
    values: np.ndarray,
    next_values: np.ndarray,
    terminated: np.ndarray,
    done: np.ndarray,
    gamma: float,
    lam: float,
) -> np.ndarray:
    """A_t = delta_t + gamma lam (1 - done_t) A_{t+1}; delta_t = r_t + gamma (1 - term_t) V(s'_t) - V(s_t)."""
    deltas = rewards + gamma * (1.0 - terminated) * next_values - values
    advantages, running = np.zeros_like(deltas), np.zeros_like(deltas[0])
    for t in reversed(range(len(deltas))):
        running = deltas[t] + gamma * lam * (1.0 - done[t]) * running
        advantages[t] = running
    return advantages


def log_softmax(logits: np.ndarray) -> np.ndarray:
    """log softmax over the last axis, stable."""
    shifted = logits - logits.max(axis=-1, keepdims=True)
    return shifted - np.log(np.exp(shifted).sum(axis=-1, keepdims=True))


@pytest.mark.parametrize("box", [False, True], ids=["softmax", "gaussian"])
@pytest.mark.parametrize("normalize", [False, True], ids=["raw-advantages", "normalized-advantages"])
@pytest.mark.parametrize("loss", ["mse", "huber"])
def test_a2c_losses_equal_the_formulas_on_the_rollout(box: bool, normalize: bool, loss: str) -> None:
    """Catches entropy's sign, terminated/done swapped in GAE, lambda or gamma lost, a wrong critic target
    or Huber loss, advantage normalisation wrong, and a Gaussian log-probability or entropy missing a term."""
    space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32) if box else gym.spaces.Discrete(2)
    gamma, lam, coef, n_envs, n_steps = 0.9, 0.7, 0.3, 2, 8
    hp = dict(hidden=(8,), n_envs=n_envs, n_steps=n_steps, gamma=gamma, gae_lambda=lam, entropy_coef=coef)
    hp.update(normalize_advantages=normalize, log_std_init=-0.4, critic_loss=loss)
    hp.update(reward_scale=0.4 if loss == "huber" else 1.0)  # errors on both sides of Huber's 1
    agent = ActorCritic(Counter(space), seed=911 + 2 * box + normalize, **hp)
    agent.learn(n_envs * (n_steps - 1))  # every row of the rollout but the last: no update yet
    actor, critic = frozen(agent.actor), frozen(agent.critic)
    log_std = None if agent.log_std is None else agent.log_std.numpy().astype(np.float64)
    agent.learn(n_envs)  # the last row, and the update
    r, metrics = agent.rollout, agent.train_metrics()
    assert ((r.done > 0) & (r.terminated == 0)).any() and (r.terminated > 0).any()  # both kinds of end

    def value(obs: np.ndarray) -> np.ndarray:
        return critic(obs.reshape(-1, 2)).numpy()[:, 0].astype(np.float64).reshape(n_steps, n_envs)

    values, next_values = value(r.obs), value(r.next_obs)
    rewards, terminated, done = (x.astype(np.float64) for x in (r.rewards, r.terminated, r.done))
    advantages = gae(rewards, values, next_values, terminated, done, gamma, lam).ravel()
    error = np.abs(advantages)  # the target is A + V(s): its error from V(s) is A
    squares = 0.5 * error**2
    critic_loss = np.mean(squares if loss == "mse" else np.where(error < 1, squares, error - 0.5))
    assert loss == "mse" or ((error < 1).any() and (error > 1).any())  # both of Huber's pieces
    if normalize:
        advantages = (advantages - advantages.mean()) / (advantages.std(ddof=1) + 1e-8)  # SB3's
    out = actor(r.obs.reshape(-1, 2)).numpy().astype(np.float64)
    if box:
        actions = r.actions.reshape(-1, 2).astype(np.float64)
        z = (actions - out) / np.exp(log_std)
        log_prob = -0.5 * np.sum(z**2, axis=-1) - np.sum(log_std) - math.log(2 * math.pi)
        entropy = np.sum(log_std) + (1.0 + math.log(2 * math.pi))  # 2 dims x (1 + log 2 pi) / 2
    else:
        logp = log_softmax(out)
        log_prob = logp[np.arange(len(logp)), r.actions.ravel()]
        entropy = float(np.mean(-np.sum(np.exp(logp) * logp, axis=-1)))
    actor_loss = -np.mean(advantages * log_prob) - coef * entropy
    assert metrics["entropy"] == pytest.approx(entropy, rel=1e-5)
    assert metrics["critic_loss"] == pytest.approx(critic_loss, rel=1e-4)
    assert metrics["actor_loss"] == pytest.approx(actor_loss, rel=1e-4, abs=1e-6)


def test_one_row_of_advantages_is_left_as_it_is() -> None:
    """The unbiased std of one row divides by zero (a ZeroDivisionError at tracing); SB3 does not normalise a
    single advantage, and neither do we: the same seed learns the same with the option on or off."""
    agents = [
        ActorCritic("CartPole-v1", seed=909, n_envs=1, n_steps=1, normalize_advantages=flag).learn(5)
        for flag in (True, False)
    ]
    for a, b in zip(agents[0].actor.weights, agents[1].actor.weights, strict=True):
        np.testing.assert_array_equal(a.numpy(), b.numpy())


class NoisyCriticAC(ActorCritic):
    """The default critic with GaussianNoise of sd 1 on its output, a layer active only in training. It is
    made after the critic's weights, so both agents draw the same initial weights."""

    def build_critic(self) -> keras.Model:
        critic = super().build_critic()
        return keras.Model(critic.inputs, keras.layers.GaussianNoise(1.0)(critic.outputs[0]), name="critic")


def test_the_advantages_come_from_a_noisy_critic_as_it_acts_not_from_its_training_noise() -> None:
    """SB3 computes the values its advantages start from in inference mode, as our off-policy agents compute
    their targets: Dropout or noise in a user's critic must not reach the actor's update. The first update
    of the actor is then the plain critic's, bit for bit (it read V(s) with the noise on)."""
    kwargs = dict(seed=3, n_envs=2, n_steps=5, normalize_advantages=False)
    plain, noisy = ActorCritic("CartPole-v1", **kwargs), NoisyCriticAC("CartPole-v1", **kwargs)
    for x, y in zip(plain.critic.weights, noisy.critic.weights, strict=True):
        np.testing.assert_array_equal(x.numpy(), y.numpy())
    plain.learn(10), noisy.learn(10)  # one rollout, one update
    for x, y in zip(plain.actor.weights, noisy.actor.weights, strict=True):
        np.testing.assert_array_equal(x.numpy(), y.numpy())
    assert noisy.critic.get_layer(index=-1).__class__ is keras.layers.GaussianNoise

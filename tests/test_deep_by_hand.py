"""Tests a mutation audit (session 40) found missing: DDPG/TD3 target updates and actor step, DQN's update,
target sync, epsilon and replay sampling. Each names the bug it catches; weights are fixed where it counts."""

from __future__ import annotations

import gymnasium as gym
import keras
import numpy as np
import pytest

from agents import DDPG, DQN, TD3
from agents.replay import Batch, ReplayBuffer

SMALL = dict(hidden=(8, 8), batch_size=8, buffer_size=200, learning_starts=10, train_freq=1, gradient_steps=1)


def weights(model: keras.Model) -> list[np.ndarray]:
    return [w.numpy().copy() for w in model.weights]


def constant_output(model: keras.Model, value: float | list[float]) -> None:
    """Every weight 0 but the last bias: the model outputs `value` whatever its inputs."""
    for w in model.weights:
        w.assign(np.zeros(w.shape, np.float32))
    model.weights[-1].assign(np.broadcast_to(np.asarray(value, np.float32), model.weights[-1].shape))


def unit_action_critic(critic: keras.Model, n_obs: int = 3) -> None:
    """Q(s, a) = the first action rescaled to [-1, 1], through one linear path of ReLUs (kept > 0)."""
    constant_output(critic, -10.0)
    hidden_0, hidden_1, head = (critic.get_layer(n) for n in ("hidden_0", "hidden_1", "q_value"))
    hidden_0.kernel.assign(np.eye(*hidden_0.kernel.shape, k=-n_obs, dtype=np.float32))
    hidden_0.bias.assign(np.eye(1, hidden_0.bias.shape[0], dtype=np.float32)[0] * 10.0)
    hidden_1.kernel.assign(np.eye(*hidden_1.kernel.shape, dtype=np.float32))
    head.kernel.assign(np.eye(head.kernel.shape[0], 1, dtype=np.float32))


# ---- DDPG and TD3 ---------------------------------------------------------------------------------------


def test_td3_targets_move_only_with_the_delayed_actor_update_and_by_polyak_towards_the_online() -> None:
    """Catches TD3 targets never updated, updated at every critic step, or Polyak's tau reversed."""
    agent = TD3("Pendulum-v1", seed=900, tau=0.25, policy_delay=2, **SMALL)
    names = list(agent.networks)
    agent.learn(10)  # no update yet (the first block comes after step learning_starts)
    start = {n: weights(agent.target_networks[n]) for n in names}
    actor_before = weights(agent.actor)
    agent.learn(1)  # critic update 1: no actor update, so no target update
    assert int(agent.optimizers["critic_optimizer"][0].iterations) == 1
    for n in names:
        for x, y in zip(weights(agent.target_networks[n]), start[n], strict=True):
            np.testing.assert_array_equal(x, y)
    for x, y in zip(weights(agent.actor), actor_before, strict=True):
        np.testing.assert_array_equal(x, y)
    agent.learn(1)  # critic update 2: the actor and every target move, once
    assert int(agent.optimizers["actor_optimizer"][0].iterations) == 1
    for n in names:
        online = weights(getattr(agent, n))
        moved = weights(agent.target_networks[n])
        assert any(not np.array_equal(x, y) for x, y in zip(moved, start[n], strict=True)), n
        for new, old, o in zip(moved, start[n], online, strict=True):
            np.testing.assert_allclose(new, 0.25 * o + 0.75 * old, rtol=1e-5, atol=1e-7)


def test_ddpg_targets_move_tau_of_the_way_to_the_online_networks_after_each_update() -> None:
    """Catches DDPG's Polyak update reversed: target <- tau target + (1 - tau) online."""
    agent = DDPG("Pendulum-v1", seed=901, tau=0.1, **SMALL)
    agent.learn(10)
    start = {n: weights(agent.target_networks[n]) for n in agent.networks}
    agent.learn(1)
    for n in agent.networks:
        online = weights(getattr(agent, n))
        assert any(not np.array_equal(o, s) for o, s in zip(online, start[n], strict=True)), n
        for new, old, o in zip(weights(agent.target_networks[n]), start[n], online, strict=True):
            np.testing.assert_allclose(new, 0.1 * o + 0.9 * old, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize(("cls", "steps"), [(DDPG, 11), (TD3, 12)])
def test_the_actor_climbs_the_critic(cls: type[DDPG], steps: int) -> None:
    """Catches the actor's loss sign flipped (the actor descending Q instead of ascending it)."""
    agent = cls("Pendulum-v1", seed=902, learning_rate=1e-2, **SMALL)
    unit_action_critic(agent.critic)  # Q(s, a) = a / 2: the higher the action, the better
    obs = np.random.default_rng(903).uniform(-1, 1, (32, 3)).astype(np.float32)
    before = agent.actor(obs).numpy()
    agent.learn(steps)  # one actor update (TD3: at its second critic update)
    assert int(agent.optimizers["actor_optimizer"][0].iterations) == 1
    after = agent.actor(obs).numpy()
    assert np.mean(after - before) > 1e-3, np.mean(after - before)


def test_ornstein_uhlenbeck_noise_restarts_from_zero_at_each_new_episode() -> None:
    """Catches the OU process carried over from one episode into the next (no reset at episode end)."""
    env = gym.make("Pendulum-v1", max_episode_steps=40)
    hp = dict(SMALL, learning_starts=0, train_freq=10**6, noise_std=1.0)
    agent = DDPG(env, seed=904, action_noise="ornstein-uhlenbeck", **hp)
    first, last = [], []
    agent.learn(1)
    for _ in range(6):
        first.append(float(np.abs(agent._noise.x).max()))  # one step from 0: sigma sqrt(dt) = 0.1
        agent.learn(39)  # the episode's last step
        last.append(float(np.abs(agent._noise.x).max()))
        agent.learn(1)  # the next episode's first step
    assert agent.episode_lengths == [40] * 6
    assert max(first) < 0.35, first  # 3.5 sigma of a single step
    assert max(last) > 0.35, last  # 40 steps of the walk go further: the check above can tell them apart


# ---- DQN --------------------------------------------------------------------------------------------------


def dqn_with_constant_networks(double: bool) -> DQN:
    """Q(s, .) = [1, 3] online and [5, 2] target, whatever s."""
    agent = DQN(
        "CartPole-v1", seed=905, double=double, gamma=0.5, hidden=(8,), batch_size=4, gradient_steps=1
    )
    constant_output(agent.q_network, [1.0, 3.0])  # the online network prefers action 1
    constant_output(agent.target_q_network, [5.0, 2.0])  # the target network prefers action 0
    return agent


@pytest.mark.parametrize(("double", "loss"), [(False, 0.4375), (True, 0.625)])
def test_dqn_update_loss_by_hand(double: bool, loss: float) -> None:
    """Catches Double DQN's next action picked by the target network, or the loss on the wrong action."""
    agent = dqn_with_constant_networks(double)
    batch = Batch(
        obs=np.zeros((1, 4, 4), np.float32),
        actions=np.array([[0, 1, 0, 1]], np.int32),
        rewards=np.array([[0.0, 1.0, 2.0, 0.0]], np.float32),
        next_obs=np.zeros((1, 4, 4), np.float32),
        terminated=np.array([[0.0, 0.0, 1.0, 0.0]], np.float32),
    )
    # Q(s, a taken) = 1, 3, 1, 3. Vanilla: y = r + 0.5 * 5 (not terminal) = 2.5, 3.5, 2, 2.5.
    # Double: a' = 1 (online), valued 2 by the target: y = 1, 2, 2, 1. The mean Huber (delta 1) of y - Q.
    result = agent._update_block(batch)
    assert float(result["loss"]) == pytest.approx(loss, rel=1e-6)


def test_dqn_target_copies_exactly_every_target_update_interval_env_steps() -> None:
    """Catches the target network synced at every step, or one step off its interval."""
    hp = dict(hidden=(8,), batch_size=8, learning_starts=10, train_freq=5, target_update_interval=30)
    agent = DQN("CartPole-v1", seed=906, **hp)
    initial = weights(agent.target_q_network)
    agent.learn(29)  # trained at steps 15, 20, 25; no sync yet
    assert any(not np.array_equal(x, y) for x, y in zip(weights(agent.q_network), initial, strict=True))
    for x, y in zip(weights(agent.target_q_network), initial, strict=True):
        np.testing.assert_array_equal(x, y)
    agent.learn(1)  # step 30 (trains, then syncs)
    for x, y in zip(weights(agent.target_q_network), weights(agent.q_network), strict=True):
        np.testing.assert_array_equal(x, y)
    agent.learn(5)  # step 35 trains; the target waits for step 60
    assert any(
        not np.array_equal(x, y)
        for x, y in zip(weights(agent.target_q_network), weights(agent.q_network), strict=True)
    )


def test_dqn_epsilon_falls_from_start_to_end() -> None:
    """Catches epsilon's linear schedule run from the wrong end."""
    agent = DQN("CartPole-v1", seed=907, epsilon_start=0.8, epsilon_end=0.1, epsilon_decay_steps=100)
    for t, eps in ((0, 0.8), (50, 0.45), (100, 0.1), (1000, 0.1)):
        agent.num_timesteps = t
        assert agent.epsilon == pytest.approx(eps)


@pytest.mark.parametrize(("epsilon", "low", "high"), [(0.0, 0.0, 0.0), (1.0, 0.3, 0.7)])
def test_dqn_explores_with_probability_epsilon(epsilon: float, low: float, high: float) -> None:
    """Catches the epsilon-greedy comparison inverted (greedy with probability epsilon)."""
    hp = dict(hidden=(8,), learning_starts=10**6, epsilon_start=epsilon, epsilon_end=epsilon)
    agent = DQN("CartPole-v1", seed=908, **hp).learn(200)  # no update: the greedy action is fixed
    buf = agent.replay_buffer
    q = np.sort(agent.q_network(buf.obs[:200]).numpy(), axis=1)
    clear = q[:, -1] - q[:, -2] > 1e-5  # a near-tie may fall either way between numpy's path and Keras'
    greedy = np.argmax(agent.q_network(buf.obs[:200]).numpy(), axis=1)
    differs = float(np.mean((buf.actions[:200] != greedy)[clear]))
    assert low <= differs <= high, differs  # epsilon 1: uniform over 2 actions differs half the time


def test_replay_samples_every_held_row_and_only_held_rows() -> None:
    """Catches sampling over the whole capacity (empty rows) or missing the newest rows."""
    buf = ReplayBuffer(100, (2,), np.dtype(np.float32))
    for i in range(10):
        buf.add(np.full(2, i), 0, float(i), np.full(2, i + 1), False)
    indices = buf.sample_indices((2000,), np.random.default_rng(909))
    assert set(indices.tolist()) == set(range(10))
    ring = ReplayBuffer(5, (2,), np.dtype(np.float32))
    for i in range(7):
        ring.add(np.full(2, i), 0, float(i), np.full(2, i + 1), False)
    rewards = ring.sample(2000, np.random.default_rng(910)).rewards
    assert set(rewards.tolist()) == {2.0, 3.0, 4.0, 5.0, 6.0}


@pytest.mark.parametrize("cls", [DQN, DDPG])
def test_an_off_policy_agent_starts_a_new_episode_after_each_one_ends(cls: type) -> None:
    """Catches an off-policy agent stepping on from an ended episode's last state instead of resetting."""
    env = gym.make("CartPole-v1" if cls is DQN else "Pendulum-v1", max_episode_steps=5)
    agent = cls(env, seed=912, hidden=(8,), learning_starts=10**6, buffer_size=100).learn(20)
    assert agent.episode_lengths == [5, 5, 5, 5]  # no early termination in CartPole's first 5 steps
    buf = agent.replay_buffer
    for i in range(19):
        joined = np.array_equal(buf.obs[i + 1], buf.next_obs[i])
        assert joined == (i % 5 != 4), i  # a transition's s' is the next one's s, except across a reset

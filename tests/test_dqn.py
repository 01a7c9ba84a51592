"""DQN: learning on CartPole and the maze, the Double DQN target, saves, subclasses, plain-Keras loading."""

from __future__ import annotations

import gymnasium as gym
import keras
import numpy as np
import pytest

import envs
from agents import evaluate, preset
from agents.deep.dqn import DQN, dqn_targets
from agents.replay import ReplayBuffer

FAST = dict(
    learning_starts=200,
    train_freq=50,
    gradient_steps=10,
    batch_size=32,
    buffer_size=2000,
    target_update_interval=100,
    epsilon_decay_steps=1000,
    hidden=(32, 32),
)


def weights(model: keras.Model) -> list[np.ndarray]:
    return [w.numpy() for w in model.weights]


def assert_same_weights(a: keras.Model, b: keras.Model) -> None:
    wa, wb = weights(a), weights(b)
    assert len(wa) == len(wb)
    for x, y in zip(wa, wb, strict=True):
        np.testing.assert_array_equal(x, y)


def test_targets_on_a_hand_made_batch():
    rewards = np.array([1.0, -1.0, 0.5])
    terminated = np.array([0.0, 1.0, 0.0])
    next_q_target = np.array([[1.0, 3.0], [5.0, 7.0], [4.0, 2.0]])
    next_q_online = np.array([[2.0, 0.0], [0.0, 1.0], [0.0, 9.0]])
    vanilla = dqn_targets(rewards, terminated, next_q_target, gamma=0.5).numpy()
    # r + 0.5 * max Q_target(s'); the terminal row keeps only its reward
    np.testing.assert_allclose(vanilla, [1.0 + 0.5 * 3.0, -1.0, 0.5 + 0.5 * 4.0])
    double = dqn_targets(rewards, terminated, next_q_target, next_q_online, gamma=0.5).numpy()
    # the online network picks a' = 0, 1, 1; the target network values it: 1.0, (terminal), 2.0
    np.testing.assert_allclose(double, [1.0 + 0.5 * 1.0, -1.0, 0.5 + 0.5 * 2.0])


def test_replay_ring_buffer_keeps_the_latest_and_round_trips():
    buf = ReplayBuffer(3, (2,), np.dtype(np.float32))
    for i in range(5):
        buf.add(np.full(2, i), i % 2, float(i), np.full(2, i + 1), i == 4)
    assert len(buf) == 3 and buf.pos == 2
    np.testing.assert_array_equal(np.sort(buf.rewards), [2.0, 3.0, 4.0])  # 0 and 1 were overwritten
    obs, actions, rewards, next_obs, terminated = buf.gather(np.array([[1, 2]]))
    assert obs.tolist() == [[[4.0, 4.0], [2.0, 2.0]]] and next_obs.tolist() == [[[5.0, 5.0], [3.0, 3.0]]]
    assert actions.tolist() == [[0, 0]] and rewards.tolist() == [[4.0, 2.0]]
    assert terminated.tolist() == [[1.0, 0.0]]
    copy = ReplayBuffer(3, (2,), np.dtype(np.float32))
    copy.set_state(buf.state())
    np.testing.assert_array_equal(copy.next_obs, buf.next_obs)
    assert (len(copy), copy.pos) == (3, 2)
    with pytest.raises(ValueError, match="obs"):
        ReplayBuffer(3, (4,), np.dtype(np.float32)).set_state(buf.state())


@pytest.mark.slow
def test_cartpole_short_run_clearly_improves():
    # rl-zoo3's update schedule (the preset's until 2026-12-22), which the bounds below were measured with
    hp = {
        **preset("dqn", "CartPole-v1")["hyperparameters"],
        "epsilon_decay_steps": 4000,
        "train_freq": 256,
        "gradient_steps": 128,
    }
    agent = DQN("CartPole-v1", seed=0, **hp).learn(8000)
    returns = evaluate(agent, "CartPole-v1", n_episodes=10, seed=123)
    # A random policy averages about 22. Greedy means after 8k steps, seed 0-3: 149, 203, 214, 105 on an
    # AVX2 machine; seeds 0-2: 92.7, 72.5, 97.0 on an AVX-512 one (its kernels round differently, so the
    # runs part ways). Greedy DQN oscillates early, so the bounds ask for a clear gain, not a level.
    assert np.mean(returns) > 60, returns
    first, last = np.mean(agent.episode_returns[:10]), np.mean(agent.episode_returns[-10:])
    assert last > 2 * first, (first, last)  # and so does the epsilon-greedy behaviour (seed 0: 24.5 -> 71.8)
    assert agent._update.experimental_get_tracing_count() == 1  # 28 update blocks, one trace


@pytest.mark.slow
def test_maze_greedy_policy_earns_the_exact_optimum():
    entry = preset("dqn", "RobotMaze-v0")
    gamma = entry["hyperparameters"]["gamma"]
    v_star, _, _ = envs.solve(gym.make("RobotMaze-v0"), gamma)
    agent = DQN("RobotMaze-v0", seed=0, **entry["hyperparameters"]).learn(entry["timesteps"])
    env = gym.make("RobotMaze-v0")
    obs, _ = env.reset(seed=0)
    start, discounted, total, t, done = obs, 0.0, 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(agent.predict(obs))
        discounted += gamma**t * reward
        total += reward
        t, done = t + 1, terminated or truncated
    assert discounted == pytest.approx(v_star[start], abs=1e-9)
    assert total == 93.0  # the optimum of the default map: all three powers, then the goal in 14 steps


def test_discrete_observations_are_one_hot_inside_the_model():
    agent = DQN("RobotMaze-v0", seed=1, **FAST).learn(400)
    assert any(isinstance(layer, keras.layers.CategoryEncoding) for layer in agent.q_network.layers)
    states = np.arange(agent.observation_space.n)
    np.testing.assert_allclose(agent.q_values(states), agent.q_network(states).numpy(), rtol=1e-5, atol=1e-5)
    assert agent.predict(343) in range(4)
    assert agent.predict(states[:5]).shape == (5,)


def test_truncation_is_stored_as_non_terminal():
    env = gym.make("RobotMaze-v0", max_episode_steps=3)
    agent = DQN(env, seed=2, **{**FAST, "learning_starts": 10_000}).learn(600)
    buf, desc = agent.replay_buffer, "".join(env.unwrapped.desc)
    ends_on_goal_or_mine = np.array([desc[s % len(desc)] in "GM" for s in buf.next_obs[: len(buf)]])
    np.testing.assert_array_equal(buf.terminated[: len(buf)] == 1.0, ends_on_goal_or_mine)
    assert 3 in agent.episode_lengths and len(buf) == 600  # some episodes were cut by the time limit


def test_save_round_trip_and_two_loads_train_alike(tmp_path):
    agent = DQN("CartPole-v1", seed=3, **{**FAST, "buffer_size": 500}).learn(730)  # the ring has wrapped
    agent.save(tmp_path / "run")
    loaded = DQN.load(tmp_path / "run")
    assert_same_weights(agent.q_network, loaded.q_network)
    assert_same_weights(agent.target_q_network, loaded.target_q_network)
    assert len(loaded.replay_buffer) == len(agent.replay_buffer) == 500
    assert loaded.replay_buffer.pos == agent.replay_buffer.pos == 230
    np.testing.assert_array_equal(loaded.replay_buffer.obs, agent.replay_buffer.obs)
    assert loaded.num_timesteps == 730 and loaded.epsilon == agent.epsilon
    assert int(loaded.optimizer.iterations) == int(agent.optimizer.iterations) == 100
    assert loaded.episode_returns == agent.episode_returns
    assert loaded._target_stale == agent._target_stale
    first, second = DQN.load(tmp_path / "run").learn(600), DQN.load(tmp_path / "run").learn(600)
    assert_same_weights(first.q_network, second.q_network)
    assert_same_weights(first.target_q_network, second.target_q_network)
    assert first.episode_returns == second.episode_returns
    assert not np.array_equal(weights(first.q_network)[0], weights(agent.q_network)[0])  # it did train on
    assert first._update.experimental_get_tracing_count() == 1


def test_same_seed_same_networks_and_training():
    a, b = DQN("CartPole-v1", seed=4, **FAST), DQN("CartPole-v1", seed=4, **FAST)
    assert_same_weights(a.q_network, b.q_network)
    a.learn(500)
    b.learn(500)
    assert_same_weights(a.q_network, b.q_network)
    assert a.episode_returns == b.episode_returns


def test_plain_keras_loads_the_q_network_in_safe_mode(tmp_path):
    for env_id, obs in (
        ("CartPole-v1", np.random.default_rng(0).normal(size=(7, 4))),
        ("RobotMaze-v0", np.arange(9)),
    ):
        agent = DQN(env_id, seed=5, **FAST).learn(300)
        agent.save(tmp_path / env_id)
        model = keras.saving.load_model(tmp_path / env_id / "q_network.keras", safe_mode=True)
        x = obs.astype(agent._obs_dtype)
        np.testing.assert_allclose(model(x).numpy(), agent.q_values(x), rtol=1e-5, atol=1e-5)


class LayerNormDQN(DQN):
    """A user's own network: layer-normalised features and a tanh layer (no numpy twin: the TF path acts)."""

    def build_q_network(self) -> keras.Model:
        inputs = keras.Input(shape=self.observation_space.shape, name="obs")
        x = keras.layers.LayerNormalization(name="norm")(inputs)
        x = keras.layers.Dense(24, activation="tanh", name="features")(x)
        return keras.Model(inputs, keras.layers.Dense(self.n_actions, name="q")(x))


def test_subclass_with_its_own_network_trains_saves_and_loads(tmp_path):
    agent = LayerNormDQN("CartPole-v1", seed=6, **FAST).learn(500)
    assert agent._acting.in_numpy and int(agent.optimizer.iterations) > 0  # a chain numpy reproduces
    probe = np.random.default_rng(3).normal(size=(7, 4)).astype(np.float32)
    np.testing.assert_allclose(agent.q_values(probe), agent.q_network(probe).numpy(), rtol=1e-5, atol=1e-5)
    agent.save(tmp_path / "custom")
    loaded = LayerNormDQN.load(tmp_path / "custom")
    assert type(loaded) is LayerNormDQN
    assert [type(layer) for layer in loaded.q_network.layers] == [
        type(layer) for layer in agent.q_network.layers
    ]
    assert_same_weights(agent.q_network, loaded.q_network)
    obs = np.random.default_rng(1).normal(size=(5, 4)).astype(np.float32)
    np.testing.assert_allclose(loaded.q_values(obs), agent.q_values(obs), rtol=1e-6)
    loaded.learn(200)
    with pytest.raises(ValueError, match="LayerNormDQN"):
        DQN.load(tmp_path / "custom")


def test_predict_greedy_and_epsilon_greedy_streams():
    agent = DQN("CartPole-v1", seed=7, **FAST).learn(300)
    obs = np.random.default_rng(2).normal(size=(6, 4)).astype(np.float32)
    assert agent._acting.in_numpy  # the numpy twin acts, and after training it still is the network
    np.testing.assert_allclose(agent.q_values(obs), agent.q_network(obs).numpy(), rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(agent.predict(obs), np.argmax(agent.q_network(obs).numpy(), axis=1))
    before = agent.rng.bit_generator.state
    actions = agent.predict(np.repeat(obs[:1], 200, axis=0), deterministic=False)
    assert len(set(actions.tolist())) == 2  # epsilon is 1 - 0.95 * 0.3 here: both actions appear
    assert agent.rng.bit_generator.state == before


class NaNObservation(gym.ObservationWrapper):
    def observation(self, observation):
        return np.full_like(observation, np.nan)


def test_non_finite_inputs_and_losses_are_refused():
    with pytest.raises(FloatingPointError, match="non-finite observation at step 0"):
        DQN(NaNObservation(gym.make("CartPole-v1")), seed=0, **FAST).learn(10)
    agent = DQN("CartPole-v1", seed=0, **FAST).learn(200)
    agent.replay_buffer.rewards[:] = np.nan  # what a corrupted buffer would feed the update
    with pytest.raises(FloatingPointError, match="non-finite loss at step 250"):
        agent.learn(100)
    agent = DQN("CartPole-v1", seed=0, **FAST)
    agent.q_network.weights[0].assign(np.full(agent.q_network.weights[0].shape, np.nan))
    # NaN weights: the loss shows them, or the weights' norm where a fused MatMul+ReLU kernel hides them
    with pytest.raises(FloatingPointError, match="non-finite (loss|weight_norm)"):
        agent.learn(300)


def test_spaces_and_hyperparameters_it_cannot_take():
    with pytest.raises(ValueError, match="Box"):
        DQN("Pendulum-v1")
    with pytest.raises(TypeError, match="n_steps"):
        DQN("CartPole-v1", n_steps=5)
    with pytest.raises(ValueError, match="batch_size"):
        DQN("CartPole-v1", batch_size=0)


def test_scale_observations_maps_the_bounds_to_plus_minus_one_inside_the_saved_model(tmp_path):
    agent = DQN("MountainCar-v0", seed=3, scale_observations=True, **FAST).learn(300)
    space = agent.observation_space
    corners = np.array([space.low, space.high, (space.low + space.high) / 2], np.float32)
    scaled = agent.q_network.get_layer("obs_scale")(corners).numpy()
    np.testing.assert_allclose(scaled, [[-1, -1], [1, 1], [0, 0]], atol=1e-6)
    agent.save(tmp_path / "scaled")
    model = keras.saving.load_model(tmp_path / "scaled" / "q_network.keras", safe_mode=True)
    x = np.random.default_rng(0).uniform(space.low, space.high, size=(5, 2)).astype(np.float32)
    np.testing.assert_allclose(model(x).numpy(), agent.q_values(x), rtol=1e-5, atol=1e-5)
    again = DQN.load(tmp_path / "scaled")
    assert again.config.scale_observations
    np.testing.assert_allclose(again.q_values(x), agent.q_values(x), rtol=1e-6)


def test_scale_observations_refuses_unbounded_and_discrete_observations():
    with pytest.raises(ValueError, match="finite bounds.*inf"):
        DQN("CartPole-v1", scale_observations=True)
    with pytest.raises(ValueError, match="finite bounds.*Discrete"):
        DQN("RobotMaze-v0", scale_observations=True)


def test_a_soft_target_moves_every_interval_trained_or_not():
    """SB3's DQN: polyak_update every target_update_interval env steps. A copy of an unchanged network is
    skipped (it changes nothing), a soft step is not: the target moves tau of the way to the online network,
    weight by weight (the largest gap's ratio, this test's first form, was 5e-5 off on other seeds: float32's
    own rounding, so it passed on seed 0 by luck). tau 0.25 also tells tau from 1 - tau.
    """
    for seed in (0, 900, 901):
        settings = {"tau": 0.25, "target_update_interval": 1, "train_freq": 4, "learning_starts": 16}
        agent = DQN("CartPole-v1", seed=seed, **settings)
        agent.learn(20)  # trained at step 20; steps 21-23 do not train
        online = [w.numpy() for w in agent.q_network.weights]
        target = [w.numpy() for w in agent.target_q_network.weights]
        assert any(not np.array_equal(o, t) for o, t in zip(online, target, strict=True))
        agent.learn(1)
        for o, now in zip(online, agent.q_network.weights, strict=True):
            np.testing.assert_array_equal(now.numpy(), o)  # step 21 does not train
        for o, t, moved in zip(online, target, agent.target_q_network.weights, strict=True):
            np.testing.assert_allclose(moved.numpy(), 0.25 * o + 0.75 * t, rtol=1e-6, atol=1e-7)


def test_weights_a_user_sets_between_learns_reach_the_target_at_the_next_interval():
    """A copy of an unchanged network is skipped, but set_weights (or load_weights, fit) between learn()
    calls changes it outside training: the target kept the network's first weights until an update and the
    interval after it (the default DQN: 250 blocks, steps 1004-2000, towards the random network), where SB3
    copies at every interval. Now the first interval of each learn() copies."""
    pretrained = DQN("CartPole-v1", seed=1, hidden=(8,)).q_network.get_weights()
    agent = DQN("CartPole-v1", seed=0, hidden=(8,), learning_starts=30, target_update_interval=10)
    agent.q_network.set_weights(pretrained)
    agent.learn(10)  # step 10: no update yet, the interval's copy
    for target, new in zip(agent.target_q_network.get_weights(), pretrained, strict=True):
        np.testing.assert_array_equal(target, new)

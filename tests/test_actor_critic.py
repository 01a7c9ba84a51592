"""ActorCritic: learning, saving, the numpy actor, continuous actions, episode boundaries, tracing."""

from __future__ import annotations

import gymnasium as gym
import keras
import numpy as np
import pytest

import envs  # registers RobotMaze-v0; solve, policy_evaluation
from agents import evaluate, load_agent, make_agent
from agents.deep.actor_critic import ActorCritic


class Counter(gym.Env):
    """obs = [episode number, step]; odd episodes terminate after 3 steps, even ones are truncated after 5."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def __init__(self) -> None:
        self.episode = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.episode += 1
        self.t = 0
        return np.array([self.episode, 0], np.float32), {}

    def step(self, action):
        self.t += 1
        odd = self.episode % 2 == 1
        terminated, truncated = odd and self.t == 3, (not odd) and self.t == 5
        return np.array([self.episode, self.t], np.float32), 1.0, terminated, truncated, {}


class NaNReward(Counter):
    def step(self, action):
        obs, _, terminated, truncated, info = super().step(action)
        return obs, (np.nan if self.t == 2 else 1.0), terminated, truncated, info


class LayerNormActor(ActorCritic):
    """A subclass with its own actor: relu, a LayerNormalization, and a skip connection (not a chain)."""

    def build_actor(self) -> keras.Model:
        inputs, x = self.observation_input()
        h = keras.layers.Dense(32, activation="relu")(x)
        h = keras.layers.LayerNormalization()(h)
        h = keras.layers.Concatenate()([h, x])
        return keras.Model(inputs, keras.layers.Dense(int(self.action_space.n), name="logits")(h))


def same_weights(a: keras.Model, b: keras.Model) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(a.get_weights(), b.get_weights(), strict=True))


def cartpole_observations(n: int = 64) -> np.ndarray:
    return np.random.default_rng(0).uniform(-0.5, 0.5, (n, 4)).astype(np.float32)


@pytest.mark.slow
def test_cartpole_preset_learns_quickly():
    agent = make_agent("actor-critic", "CartPole-v1", seed=0)
    assert np.mean(evaluate(agent, "CartPole-v1", 5, seed=0)) < 100  # the untrained policy
    best = 0.0
    while agent.num_timesteps < 20_000 and best <= 150:
        agent.learn(2_000)
        if np.mean(agent.episode_returns[-10:]) > 150:
            best = np.mean(evaluate(agent, "CartPole-v1", 5, seed=0))
    assert best > 150


def test_no_retracing_and_the_numpy_actor_matches_keras(tmp_path):
    agent = ActorCritic("CartPole-v1", seed=1, n_envs=4, n_steps=5)
    agent.learn(400)
    agent.save(tmp_path / "a")
    agent.predict(cartpole_observations(3))
    agent.learn(400)
    assert agent._update.experimental_get_tracing_count() == 1
    obs = cartpole_observations()
    np.testing.assert_allclose(agent._policy(obs), agent.actor(obs).numpy(), rtol=1e-5, atol=1e-6)
    loaded = ActorCritic.load(tmp_path / "a")
    loaded.learn(400)
    assert loaded._update.experimental_get_tracing_count() == 1
    assert np.isfinite(list(loaded.train_metrics().values())).all()


def test_same_seed_same_weights_and_learn_in_pieces():
    a = ActorCritic("CartPole-v1", seed=3, n_envs=4, n_steps=5)
    b = ActorCritic("CartPole-v1", seed=3, n_envs=4, n_steps=5)
    a.learn(600)
    b.learn(200)
    b.learn(400)
    assert same_weights(a.actor, b.actor) and same_weights(a.critic, b.critic)
    assert a.episode_returns == b.episode_returns and a.num_timesteps == b.num_timesteps == 600
    c = ActorCritic("CartPole-v1", seed=4, n_envs=4, n_steps=5, learning_rate_decay_steps=800)
    c.learn(600)
    assert not same_weights(a.actor, c.actor)
    np.testing.assert_allclose(
        float(c.actor_optimizer.learning_rate), 7e-4 * (1 - 0.9 * 600 / 800), rtol=1e-5
    )


def test_save_round_trip_and_two_loads_trained_alike(tmp_path):
    agent = ActorCritic("CartPole-v1", seed=5, n_envs=4, n_steps=5, optimizer="adam")
    agent.learn(1000)
    agent.save(tmp_path / "run")
    assert {"actor.keras", "critic.keras", "optimizers.npz", "state.npz"} <= {
        p.name for p in (tmp_path / "run").iterdir()
    }
    obs = cartpole_observations()
    first, second = load_agent(tmp_path / "run"), ActorCritic.load(tmp_path / "run")
    np.testing.assert_array_equal(first.predict(obs), agent.predict(obs))
    np.testing.assert_array_equal(
        first.predict(obs, deterministic=False), agent.predict(obs, deterministic=False)
    )
    assert first.num_timesteps == 1000 and first.episode_returns == agent.episode_returns
    first.learn(1000)
    second.learn(1000)
    assert same_weights(first.actor, second.actor) and same_weights(first.critic, second.critic)
    assert first.episode_returns == second.episode_returns


def test_saved_actor_loads_in_plain_keras_with_the_same_argmax(tmp_path):
    for env_id, obs in (("CartPole-v1", cartpole_observations()), ("RobotMaze-v0", np.arange(392))):
        agent = ActorCritic(env_id, seed=0, n_envs=2, n_steps=8)
        agent.learn(400)
        agent.save(tmp_path / env_id)
        actor = keras.saving.load_model(tmp_path / env_id / "actor.keras", safe_mode=True)
        np.testing.assert_array_equal(np.argmax(actor.predict(obs, verbose=0), axis=1), agent.predict(obs))
        critic = keras.saving.load_model(tmp_path / env_id / "critic.keras", safe_mode=True)
        assert critic.predict(obs, verbose=0).shape == (len(obs), 1)


def test_subclass_with_its_own_actor_trains_saves_and_loads(tmp_path):
    agent = LayerNormActor("CartPole-v1", seed=0, n_envs=4, n_steps=5)
    assert not agent._policy.in_numpy  # not a chain: it runs the model itself, traced
    before = agent.actor.get_weights()
    agent.learn(1000)
    assert not all(np.array_equal(x, y) for x, y in zip(before, agent.actor.get_weights(), strict=True))
    agent.save(tmp_path / "sub")
    loaded = LayerNormActor.load(tmp_path / "sub")
    assert isinstance(loaded, LayerNormActor)
    assert any(isinstance(layer, keras.layers.LayerNormalization) for layer in loaded.actor.layers)
    obs = cartpole_observations()
    np.testing.assert_array_equal(loaded.predict(obs), agent.predict(obs))
    loaded.learn(200)
    with pytest.raises(ValueError, match="LayerNormActor"):
        ActorCritic.load(tmp_path / "sub")


def test_continuous_actions_stay_inside_the_bounds_and_obs_are_normalised(tmp_path):
    agent = ActorCritic(
        "Pendulum-v1", seed=0, n_envs=4, n_steps=5, log_std_init=1.5, normalize_observations=True
    )
    agent.learn(2000)
    raw = agent.rollout.actions[: agent.rollout.t] if agent.rollout.t else agent.rollout.actions
    assert np.abs(raw).max() > 2.0  # the Gaussian samples beyond the bounds...
    obs = np.random.default_rng(0).uniform(-1, 1, (256, 3)).astype(np.float32) * [1, 1, 8]
    actions = agent.predict(obs, deterministic=False)
    assert (
        actions.shape == (256, 1) and actions.min() >= -2.0 and actions.max() <= 2.0
    )  # ...the env never does
    assert agent.action_space.contains(agent.predict(obs[0]))
    assert agent.obs_moments.count > 0 and abs(agent.obs_moments.mean[2]) < 8  # running statistics collected
    np.testing.assert_allclose(agent._policy(obs), agent.actor(obs).numpy(), rtol=1e-4, atol=1e-5)
    agent.save(tmp_path / "pend")
    actor = keras.saving.load_model(tmp_path / "pend" / "actor.keras", safe_mode=True)
    np.testing.assert_allclose(
        np.clip(actor.predict(obs, verbose=0), -2, 2), agent.predict(obs), rtol=1e-5, atol=1e-5
    )
    loaded = ActorCritic.load(tmp_path / "pend")
    np.testing.assert_array_equal(loaded.obs_moments.mean, agent.obs_moments.mean)
    np.testing.assert_array_equal(loaded.obs_moments.var, agent.obs_moments.var)
    np.testing.assert_array_equal(loaded.log_std.numpy(), agent.log_std.numpy())


def test_no_stored_transition_crosses_an_episode_boundary():
    agent = ActorCritic(Counter(), seed=0, n_envs=2, n_steps=40)
    agent.learn(agent.config.n_envs * 25)  # 25 rows of the rollout, no update yet
    r = agent.rollout
    n = r.t
    assert n == 25
    obs, nxt, done, term = r.obs[:n], r.next_obs[:n], r.done[:n], r.terminated[:n]
    # s' is always the step after s in the same episode, the final state included: the vector env resets
    # in the step that ends an episode (same-step autoreset), and s' comes from info["final_obs"].
    np.testing.assert_array_equal(nxt[..., 0], obs[..., 0])
    np.testing.assert_array_equal(nxt[..., 1], obs[..., 1] + 1)
    # Truncations bootstrap from their true final observation, terminations do not bootstrap.
    truncated = (done > 0) & (term == 0)
    assert truncated.any() and (nxt[..., 1][truncated] == 5).all()
    assert (term > 0).any() and (nxt[..., 1][term > 0] == 3).all()
    odd = nxt[..., 0] % 2 == 1
    assert ((done > 0) == ((odd & (nxt[..., 1] == 3)) | (~odd & (nxt[..., 1] == 5)))).all()
    # The row after an ended episode starts the next one at step 0.
    ended = done[:-1] > 0
    assert (obs[1:][ended][..., 1] == 0).all()
    assert agent.episode_lengths[:4] == [3, 3, 5, 5]


def test_non_finite_rewards_are_refused_naming_the_step():
    agent = ActorCritic(NaNReward(), seed=0, n_envs=2, n_steps=4)
    with pytest.raises(FloatingPointError, match="reward from the env at step 2"):
        agent.learn(8)


def test_bad_hyperparameters_and_spaces_are_refused():
    with pytest.raises(TypeError, match="lerning_rate"):
        ActorCritic("CartPole-v1", lerning_rate=0.1)
    with pytest.raises(ValueError, match="n_steps"):
        ActorCritic("CartPole-v1", n_steps=0)
    env = gym.make("CartPole-v1")
    env.action_space = gym.spaces.MultiDiscrete([2, 2])
    with pytest.raises(ValueError, match="MultiDiscrete"):
        ActorCritic(env)
    with pytest.raises(TypeError, match="vectorization"):
        ActorCritic("Pendulum-v1", vectorization="native")


@pytest.mark.slow
def test_robot_maze_preset_finds_the_exact_optimum():
    env = gym.make("RobotMaze-v0")
    agent = make_agent("actor-critic", env, seed=0)
    _, _, optimal = envs.solve(env, agent.config.gamma)
    agent.learn(20_000)
    greedy = agent.predict(np.arange(env.observation_space.n))
    start = int(env.reset(seed=0)[0])
    value = envs.policy_evaluation(env, greedy, agent.config.gamma)
    best = envs.policy_evaluation(env, optimal, agent.config.gamma)
    assert value[start] == pytest.approx(best[start], abs=1e-9)


def test_normalised_observations_are_clipped_and_statistics_follow_each_update():
    agent = ActorCritic("Pendulum-v1", seed=0, n_envs=2, n_steps=5, normalize_observations=True)
    features = keras.Model(agent.actor.inputs, agent.actor.get_layer("obs_clip_out").output)
    agent.learn(10)  # one rollout, one update: the statistics of exactly that rollout come after it
    assert agent.obs_moments.count == 10
    norm = agent.actor.get_layer("obs_norm")
    np.testing.assert_allclose(norm.moving_mean.numpy(), agent.obs_moments.mean, rtol=1e-6)
    far = np.array([[1e6, -1e6, 0.0]], np.float32)
    out = features(far).numpy()
    assert np.abs(out).max() <= 10.0 + 1e-5 and out[0, 0] > 9.99 and out[0, 1] < -9.99  # SB3 clips at 10


def test_return_normalizer_is_vecnormalize_arithmetic():
    from agents.deep.normalization import ReturnNormalizer

    rng = np.random.default_rng(0)
    rewards = rng.normal(-3.0, 2.0, (30, 3))
    done = rng.random((30, 3)) < 0.1
    norm = ReturnNormalizer(3, gamma=0.9)
    returns, seen = np.zeros(3), []
    for t in range(30):
        returns = 0.9 * returns + rewards[t]  # SB3: returns * gamma + reward, then ret_rms.update(returns)
        seen.append(returns.copy())
        expected = np.clip(rewards[t] / np.sqrt(np.var(seen) + 1e-8), -10, 10)
        np.testing.assert_allclose(norm(rewards[t], done[t]), expected, rtol=1e-10)
        returns[done[t]] = 0.0  # a finished episode's return starts again
    assert norm.moments.count == 90
    assert np.abs(ReturnNormalizer(1, 0.99)(np.array([5.0]), np.array([False]))).max() == 10  # clipped


def test_normalized_rewards_are_what_the_update_learns_from_and_are_saved(tmp_path):
    from agents.deep.normalization import ReturnNormalizer

    agent = ActorCritic(Counter(), seed=0, n_envs=2, n_steps=40, normalize_rewards=True, reward_scale=0.5)
    agent.learn(2 * 25)  # 25 rows, no update yet: every reward of the Counter is 1
    r, replay = agent.rollout, ReturnNormalizer(2, agent.config.gamma)
    expected = [0.5 * replay(np.ones(2), r.done[t] > 0) for t in range(25)]
    np.testing.assert_allclose(r.rewards[:25], expected, rtol=1e-6)
    assert agent.episode_returns[:4] == [3.0, 3.0, 5.0, 5.0]  # reported raw
    agent = ActorCritic("Pendulum-v1", seed=0, n_envs=2, n_steps=5, normalize_rewards=True)
    agent.learn(420)
    agent.save(tmp_path / "run")
    first, second = ActorCritic.load(tmp_path / "run"), ActorCritic.load(tmp_path / "run")
    for loaded in (first, second):
        saved, restored = agent.reward_normalizer.moments, loaded.reward_normalizer.moments
        assert restored.count == saved.count == 420
        np.testing.assert_array_equal(restored.var, saved.var)
    first.learn(200)
    second.learn(200)
    assert same_weights(first.actor, second.actor) and same_weights(first.critic, second.critic)
    assert first.reward_normalizer.moments.var == second.reward_normalizer.moments.var
    with pytest.raises(TypeError, match="normalize_rewards"):
        ActorCritic("Pendulum-v1", normalize_rewards="yes")


def test_gsde_log_std_is_the_spread_of_the_noise_it_samples():
    from agents.deep.policies import gsde_log_std, gsde_noise, sample_gsde_matrices

    rng = np.random.default_rng(0)
    features = rng.normal(size=(3, 5)).astype(np.float32)
    log_std = rng.normal(-0.5, 0.3, (5, 2)).astype(np.float32)
    draws = np.stack([gsde_noise(features, sample_gsde_matrices(log_std, 3, rng)) for _ in range(20_000)])
    predicted = np.exp(gsde_log_std(features, log_std).numpy())
    np.testing.assert_allclose(draws.std(axis=0), predicted, rtol=0.03)
    np.testing.assert_allclose(draws.mean(axis=0), 0.0, atol=0.05 * predicted.max())


def test_gsde_explores_linearly_in_the_features_with_matrices_held_between_draws(tmp_path):
    hp = dict(n_envs=2, n_steps=8, use_sde=True, sde_sample_freq=4, log_std_init=-1.0)
    agent = ActorCritic("MountainCarContinuous-v0", seed=0, normalize_observations=True, **hp)
    assert agent.log_std.shape == (64, 1) and agent._features.in_numpy  # one row per feature of f(s)
    agent.learn(2 * 2)
    first = agent._exploration.copy()
    agent.learn(2 * 4)  # rows 0-3 drawn with `first`, rows 4-5 with a new draw at row 4
    second = agent._exploration
    assert first.shape == (2, 64, 1) and not np.array_equal(first, second)
    r = agent.rollout
    features, mean = (x.numpy() for x in agent._actor_with_features(r.obs[:6].reshape(-1, 2)))
    noise = (r.actions[:6].reshape(-1, 1) - mean).reshape(6, 2, 1)
    features = features.reshape(6, 2, 64)
    for t in range(6):
        theta = first if t < 4 else second
        np.testing.assert_allclose(noise[t], np.einsum("bi,bij->bj", features[t], theta), atol=1e-5)
    agent.learn(2 * 4)  # an update: log_std trained, still the actor gives the greedy mean
    obs = np.random.default_rng(1).uniform(-1, 1, (64, 2)).astype(np.float32)
    agent.save(tmp_path / "sde")
    actor = keras.saving.load_model(tmp_path / "sde" / "actor.keras", safe_mode=True)
    np.testing.assert_allclose(np.clip(actor.predict(obs, verbose=0), -1, 1), agent.predict(obs), atol=1e-6)
    sampled = agent.predict(obs, deterministic=False)
    assert sampled.shape == (64, 1) and not np.array_equal(sampled, agent.predict(obs))
    first, second = ActorCritic.load(tmp_path / "sde"), ActorCritic.load(tmp_path / "sde")
    np.testing.assert_array_equal(first.log_std.numpy(), agent.log_std.numpy())
    first.learn(40)
    second.learn(40)
    assert same_weights(first.actor, second.actor)
    np.testing.assert_array_equal(first.log_std.numpy(), second.log_std.numpy())


def test_gsde_needs_box_actions_and_a_sample_frequency_of_minus_one_or_more():
    with pytest.raises(ValueError, match="use_sde needs a Box action space"):
        ActorCritic("CartPole-v1", use_sde=True)
    with pytest.raises(ValueError, match="sde_sample_freq"):
        ActorCritic("Pendulum-v1", use_sde=True, sde_sample_freq=0)

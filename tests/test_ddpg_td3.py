"""DDPG and TD3: spaces, bounded actors, two-input critics, TD3's target, exact resume, saves, learning."""

from __future__ import annotations

import gymnasium as gym
import keras
import numpy as np
import pytest

from agents import DDPG, TD3, evaluate, load_agent, make_agent
from agents.deep.noise import OrnsteinUhlenbeckNoise

FAST = dict(hidden=(32, 32), batch_size=32, learning_starts=100, buffer_size=3000)


class Reach(gym.Env):
    """A contextual bandit with asymmetric action bounds: reward -|a - target(obs)|^2, 10 steps an episode.

    The best action lies inside the bounds (low [-1, 0], high [2, 5]), so a learned actor must not sit at
    a bound, and one that has learned it is easy to check.
    """

    observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    action_space = gym.spaces.Box(np.array([-1.0, 0.0], np.float32), np.array([2.0, 5.0], np.float32))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        self._obs = self.np_random.uniform(-1, 1, 3).astype(np.float32)
        return self._obs, {}

    @staticmethod
    def best(obs: np.ndarray) -> np.ndarray:
        return np.stack([0.5 + 1.0 * obs[..., 0], 2.5 + 2.0 * obs[..., 1]], axis=-1)

    def step(self, action):
        reward = -float(np.sum((np.asarray(action) - self.best(self._obs)) ** 2))
        self._t += 1
        self._obs = self.np_random.uniform(-1, 1, 3).astype(np.float32)
        return self._obs, reward, False, self._t >= 10, {}


def weights(model: keras.Model) -> list[np.ndarray]:
    return [w.numpy() for w in model.weights]


def assert_same_agent(a: DDPG, b: DDPG) -> None:
    """Every network, target network and optimiser state equal, and the same training history."""
    for name in a.networks:
        for x, y in zip(weights(getattr(a, name)), weights(getattr(b, name)), strict=True):
            np.testing.assert_array_equal(x, y)
        for x, y in zip(weights(a.target_networks[name]), weights(b.target_networks[name]), strict=True):
            np.testing.assert_array_equal(x, y)
    for name, (optimizer, _) in a.optimizers.items():
        other = b.optimizers[name][0]
        for x, y in zip(optimizer.variables, other.variables, strict=True):
            np.testing.assert_array_equal(x.numpy(), y.numpy())
    assert a.episode_returns == b.episode_returns and a.num_timesteps == b.num_timesteps


# ---- spaces and hyperparameters ---------------------------------------------------------------------


@pytest.mark.parametrize("cls", [DDPG, TD3])
def test_spaces_and_hyperparameters_it_cannot_take(cls):
    with pytest.raises(ValueError, match=r"Box action space, got Discrete\(2\)"):
        cls("CartPole-v1")
    with pytest.raises(ValueError, match=r"Box observation space, got Discrete\(16\)"):
        cls(gym.make("FrozenLake-v1"))
    unbounded = gym.make("Pendulum-v1")
    unbounded.action_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)
    with pytest.raises(ValueError, match="finite action bounds"):
        cls(unbounded)
    with pytest.raises(TypeError, match="n_steps"):
        cls("Pendulum-v1", n_steps=5)
    with pytest.raises(ValueError, match="noise_std"):
        cls("Pendulum-v1", noise_std=-0.1)
    with pytest.raises(ValueError, match="ornstein"):
        cls("Pendulum-v1", action_noise="uniform")


def test_td3_only_hyperparameters():
    with pytest.raises(TypeError, match="policy_delay"):
        DDPG("Pendulum-v1", policy_delay=2)
    with pytest.raises(ValueError, match="policy_delay"):
        TD3("Pendulum-v1", policy_delay=0)
    hp = TD3("Pendulum-v1", **FAST).hyperparameters
    assert (hp["policy_delay"], hp["target_policy_noise"], hp["target_noise_clip"]) == (2, 0.2, 0.5)
    assert DDPG("Pendulum-v1").hyperparameters["hidden"] == [400, 300]  # SB3's and rl-zoo3's net_arch


# ---- networks ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("cls", [DDPG, TD3])
def test_critics_take_observations_and_actions_and_give_one_value(cls):
    agent = cls(Reach(), seed=0, **FAST)
    obs = np.random.default_rng(0).uniform(-1, 1, (7, 3)).astype(np.float32)
    actions = np.random.default_rng(1).uniform([-1, 0], [2, 5], (7, 2)).astype(np.float32)
    assert len(agent.critics) == (2 if cls is TD3 else 1) and agent.critics[0] is agent.critic
    for critic in agent.critics:
        assert critic([obs, actions]).shape == (7, 1)
    if cls is TD3:  # twins, not copies
        assert not np.array_equal(weights(agent.critic)[0], weights(agent.critic_2)[0])


def test_actor_stays_within_asymmetric_bounds_even_when_saturated():
    agent = TD3(Reach(), seed=1, **FAST)
    low, high = agent.action_space.low, agent.action_space.high
    obs = np.random.default_rng(2).uniform(-1, 1, (64, 3)).astype(np.float32)
    actions = agent.predict(obs)
    assert actions.shape == (64, 2) and actions.dtype == np.float32
    assert np.all(actions >= low) and np.all(actions <= high)
    unit = agent.actor.get_layer("unit_action")
    unit.kernel.assign(1e4 * np.sign(np.random.default_rng(3).normal(size=unit.kernel.shape)))
    agent._acting.refresh()
    saturated = agent.predict(obs)
    assert np.all(saturated >= low) and np.all(saturated <= high)
    np.testing.assert_allclose(saturated.min(axis=0), low)  # tanh at -1 and +1 reach both bounds exactly
    np.testing.assert_allclose(saturated.max(axis=0), high)
    agent.learn(300)  # exploration (uniform, then actor + noise) stays within the bounds too
    taken = agent.replay_buffer.actions[: len(agent.replay_buffer)]
    assert np.all(taken >= low) and np.all(taken <= high)


def test_exploration_noise_is_relative_to_the_action_range():
    agent = DDPG(Reach(), seed=4, **{**FAST, "learning_starts": 0, "noise_std": 0.1})
    obs = np.zeros(3, np.float32)
    mean = agent.predict(obs)
    spread = np.std([agent._explore(obs) - mean for _ in range(4000)], axis=0)
    np.testing.assert_allclose(spread, 0.1 * np.array([1.5, 2.5]), rtol=0.06)  # sigma x half the range


def test_noise_sigma_falls_linearly_to_its_final_value_and_then_stays():
    hp = {**FAST, "learning_starts": 0, "noise_std": 0.5, "noise_std_final": 0.1, "noise_decay_steps": 200}
    agent = DDPG(Reach(), seed=4, **hp)
    obs = np.zeros(3, np.float32)
    mean = agent.predict(obs)
    agent.num_timesteps = 100  # halfway: sigma 0.3, measured as the spread of the explored actions
    spread = np.std([agent._explore(obs) - mean for _ in range(4000)], axis=0)
    np.testing.assert_allclose(spread, 0.3 * np.array([1.5, 2.5]), rtol=0.06)
    agent.num_timesteps = 1000
    agent._explore(obs)
    np.testing.assert_allclose(agent._noise.sigma, [0.1, 0.1])
    with pytest.raises(ValueError, match="noise_decay_steps must be > 0"):
        DDPG(Reach(), noise_std_final=0.1)
    with pytest.raises(ValueError, match="noise_decay_steps needs a noise_std_final"):
        DDPG(Reach(), noise_decay_steps=100)
    with pytest.raises(ValueError, match="noise_std_final must be >= 0"):
        DDPG(Reach(), noise_std_final=-0.1, noise_decay_steps=100)


def test_ornstein_uhlenbeck_noise_is_correlated_restarts_with_each_episode_and_is_saved(tmp_path):
    noise, rng = OrnsteinUhlenbeckNoise(np.full(1, 0.5)), np.random.default_rng(0)
    path = np.array([noise(rng)[0] for _ in range(2000)])
    assert np.corrcoef(path[:-1], path[1:])[0, 1] > 0.95  # Gaussian noise would give about 0
    noise.reset()
    np.testing.assert_array_equal(noise.x, [0.0])
    agent = DDPG("Pendulum-v1", seed=5, action_noise="ornstein-uhlenbeck", **FAST).learn(250)
    assert np.any(agent._noise.x != 0.0)
    agent.save(tmp_path / "mid-episode")
    np.testing.assert_array_equal(DDPG.load(tmp_path / "mid-episode")._noise.x, agent._noise.x)


def test_plain_keras_loads_the_actor_and_critics_in_safe_mode(tmp_path):
    agent = TD3(Reach(), seed=6, **FAST).learn(250)
    agent.save(tmp_path / "save")
    obs = np.random.default_rng(4).uniform(-1, 1, (9, 3)).astype(np.float32)
    actor = keras.saving.load_model(tmp_path / "save" / "actor.keras", safe_mode=True)
    np.testing.assert_allclose(actor(obs).numpy(), agent.predict(obs), rtol=1e-5, atol=1e-5)
    actions = agent.predict(obs)
    for file, critic in (("critic.keras", agent.critic), ("critic_2.keras", agent.critic_2)):
        plain = keras.saving.load_model(tmp_path / "save" / file, safe_mode=True)
        assert plain([obs, actions]).shape == (9, 1)
        np.testing.assert_allclose(plain([obs, actions]).numpy(), critic([obs, actions]).numpy(), rtol=1e-6)


# ---- the targets ------------------------------------------------------------------------------------


def constant_output(model: keras.Model, value: float) -> None:
    """Every weight 0 but the last bias: the model outputs `value` whatever its inputs."""
    for w in model.weights:
        w.assign(np.zeros(w.shape, np.float32))
    model.weights[-1].assign(np.full(model.weights[-1].shape, value, np.float32))


def unit_action_critic(critic: keras.Model) -> None:
    """Q(s, a) = the action rescaled to [-1, 1] (Pendulum: a / 2), through one linear path of ReLUs."""
    constant_output(critic, -10.0)
    n_obs = 3  # the first hidden layer sees [observation features, unit action]
    hidden_0, hidden_1, head = (critic.get_layer(n) for n in ("hidden_0", "hidden_1", "q_value"))
    hidden_0.kernel.assign(np.eye(*hidden_0.kernel.shape, k=-n_obs, dtype=np.float32))  # unit 0 <- action
    hidden_0.bias.assign(np.eye(1, hidden_0.bias.shape[0], dtype=np.float32)[0] * 10.0)  # keeps it > 0
    hidden_1.kernel.assign(np.eye(*hidden_1.kernel.shape, dtype=np.float32))
    head.kernel.assign(np.eye(head.kernel.shape[0], 1, dtype=np.float32))


def test_td3_target_takes_the_smaller_twin_and_smooths_the_target_action():
    agent = TD3("Pendulum-v1", seed=7, gamma=0.5, **FAST)
    targets = agent.target_networks
    constant_output(targets["actor"], 0.0)
    targets["actor"].get_layer("unit_action").bias.assign([np.arctanh(0.9)])  # mu'(s') = 0.9 (unit) = 1.8
    unit_action_critic(targets["critic"])
    constant_output(targets["critic_2"], 100.0)
    rewards = np.array([1.0, 1.0, 1.0, 1.0, -2.0], np.float32)
    terminated = np.array([0.0, 0.0, 0.0, 0.0, 1.0], np.float32)
    next_obs = np.random.default_rng(5).normal(size=(5, 3)).astype(np.float32)
    smoothing = np.array([[0.0], [1.0], [5.0], [-10.0], [0.0]], np.float32)
    y = agent.td_targets(rewards, next_obs, terminated, smoothing).numpy()
    # noise 0.2 x smoothing, clipped to +-0.5; the noisy unit action clipped to [-1, 1]; min picks Q'_1
    np.testing.assert_allclose(
        y, [1 + 0.5 * 0.9, 1 + 0.5 * 1.0, 1 + 0.5 * 1.0, 1 + 0.5 * 0.4, -2.0], rtol=1e-5
    )
    y_plain = agent.td_targets(rewards, next_obs, terminated).numpy()
    np.testing.assert_allclose(y_plain, [1.45, 1.45, 1.45, 1.45, -2.0], rtol=1e-5)
    constant_output(targets["critic_2"], -3.0)  # now the second twin is the smaller one everywhere
    y = agent.td_targets(rewards, next_obs, terminated, smoothing).numpy()
    np.testing.assert_allclose(y, [1 - 1.5, 1 - 1.5, 1 - 1.5, 1 - 1.5, -2.0], rtol=1e-5)


def test_ddpg_target_is_the_target_critic_at_the_target_action():
    agent = DDPG("Pendulum-v1", seed=8, gamma=0.9, **FAST)
    constant_output(agent.target_networks["actor"], 0.0)
    agent.target_networks["actor"].get_layer("unit_action").bias.assign([np.arctanh(-0.5)])
    unit_action_critic(agent.target_networks["critic"])
    rewards, terminated = np.array([2.0, 0.0], np.float32), np.array([0.0, 1.0], np.float32)
    y = agent.td_targets(rewards, np.zeros((2, 3), np.float32), terminated)
    np.testing.assert_allclose(y.numpy(), [2.0 + 0.9 * -0.5, 0.0], rtol=1e-5)


def test_policy_delay_counts_critic_updates_over_the_whole_run():
    agent = TD3("Pendulum-v1", seed=9, **{**FAST, "train_freq": 10, "gradient_steps": 3, "policy_delay": 2})
    agent.learn(150)  # blocks at steps 110, 120, ..., 150: 5 blocks of 3 critic updates
    assert int(agent.optimizers["critic_optimizer"][0].iterations) == 15
    assert int(agent.optimizers["actor_optimizer"][0].iterations) == 7  # updates 2, 4, ..., 14
    assert agent._update.experimental_get_tracing_count() == 1
    metrics = agent.train_metrics()
    assert (
        set(metrics) == {"critic_loss", "actor_loss", "weight_norm"}
        and np.isfinite(list(metrics.values())).all()
    )


# ---- saves and resume -------------------------------------------------------------------------------


@pytest.mark.slow  # a few hundred updates, four times over (the fast loop stays under a minute)
@pytest.mark.parametrize(("cls", "noise"), [(TD3, "normal"), (DDPG, "ornstein-uhlenbeck")])
def test_resume_is_exact(tmp_path, cls, noise):
    """2 x 200 steps equal 200 + save/load + 200 (200 ends Pendulum's first episode), and 150 + 250 too."""
    hp = {**FAST, "action_noise": noise, "buffer_size": 300, "train_freq": 5, "gradient_steps": 5}
    if noise == "ornstein-uhlenbeck":  # and a sigma that falls over the run, across the save
        hp.update(noise_std_final=0.02, noise_decay_steps=300)
    whole = cls("Pendulum-v1", seed=10, **hp).learn(400)  # the ring buffer wraps after the load
    cls("Pendulum-v1", seed=10, **hp).learn(200).save(tmp_path / "half")
    resumed = cls.load(tmp_path / "half").learn(200)
    assert_same_agent(whole, resumed)
    assert resumed._update.experimental_get_tracing_count() == 1
    pieces = cls("Pendulum-v1", seed=10, **hp).learn(150).learn(250)
    assert_same_agent(whole, pieces)
    twice, again = cls.load(tmp_path / "half").learn(120), load_agent(tmp_path / "half").learn(120)
    assert_same_agent(twice, again)


@pytest.mark.slow
def test_same_seed_same_results_other_seed_other_results():
    hp = {**FAST, "train_freq": 4, "gradient_steps": 4}
    a, b, c = (TD3("Pendulum-v1", seed=s, **hp).learn(300) for s in (11, 11, 12))
    assert_same_agent(a, b)
    assert a.episode_returns != c.episode_returns


class LayerNormTD3(TD3):
    """A user's own networks: a layer-normalised actor (a chain numpy reproduces) and a wider critic."""

    def build_actor(self) -> keras.Model:
        obs = keras.Input(self.observation_space.shape, name="obs")
        x = keras.layers.Dense(24, activation="tanh")(keras.layers.LayerNormalization()(obs))
        x = keras.layers.Dense(self.action_space.shape[0], activation="tanh")(x)
        half, middle = (self._high - self._low) / 2, (self._high + self._low) / 2
        return keras.Model(obs, keras.layers.Rescaling(half.tolist(), offset=middle.tolist())(x))

    def build_critic(self) -> keras.Model:
        obs = keras.Input(self.observation_space.shape)
        action = keras.Input(self.action_space.shape)
        x = keras.layers.Concatenate()([obs, action])
        x = keras.layers.Dense(48, activation="elu")(x)
        return keras.Model([obs, action], keras.layers.Dense(1)(x))


def test_subclass_with_its_own_networks_trains_saves_and_loads(tmp_path):
    agent = LayerNormTD3(Reach(), seed=13, **FAST).learn(300)
    assert agent._acting.in_numpy and int(agent.optimizers["actor_optimizer"][0].iterations) > 0
    agent.save(tmp_path / "custom")
    loaded = LayerNormTD3.load(tmp_path / "custom", env=Reach())
    assert type(loaded) is LayerNormTD3
    assert [type(x) for x in loaded.critic.layers] == [type(x) for x in agent.critic.layers]
    assert_same_agent(agent, loaded)
    obs = np.random.default_rng(6).uniform(-1, 1, (5, 3)).astype(np.float32)
    np.testing.assert_allclose(loaded.predict(obs), agent.predict(obs), rtol=1e-6)
    np.testing.assert_array_equal(agent.predict(obs), agent.predict(obs, deterministic=False))
    loaded.learn(100)
    with pytest.raises(ValueError, match="LayerNormTD3"):
        TD3.load(tmp_path / "custom", env=Reach())


def test_a_save_that_does_not_fit_the_env_is_refused(tmp_path):
    DDPG("Pendulum-v1", seed=14, **FAST).save(tmp_path / "p")
    with pytest.raises(ValueError, match="does not fit"):
        DDPG.load(tmp_path / "p", env=gym.make("MountainCarContinuous-v0"))


# ---- learning ---------------------------------------------------------------------------------------


@pytest.mark.slow  # a learning test
@pytest.mark.parametrize("cls", [DDPG, TD3])
def test_learns_the_best_action_of_a_bandit_with_asymmetric_bounds(cls):
    agent = cls(Reach(), seed=15, **{**FAST, "gamma": 0.0, "learning_starts": 200}).learn(1500)
    obs = np.random.default_rng(7).uniform(-1, 1, (200, 3)).astype(np.float32)
    error = np.abs(agent.predict(obs) - Reach.best(obs))
    assert error.mean() < 0.25, error.mean(axis=0)  # a constant middle action would be off by 0.5 and 1.0
    assert np.mean(evaluate(agent, Reach(), n_episodes=5, seed=0)) > -2.0  # random actions: about -30


@pytest.mark.slow
@pytest.mark.parametrize("name", ["td3", "ddpg"])
def test_pendulum_improves_clearly_over_random(name):
    agent = make_agent(name, "Pendulum-v1", seed=16, hidden=(64, 64), learning_starts=1000).learn(6000)
    returns = evaluate(agent, "Pendulum-v1", n_episodes=10, seed=10_000)
    assert np.mean(returns) > -700, returns  # a random policy: about -1200 to -1500


def test_mixed_bfloat16_hidden_layers_train_save_and_act_as_their_model(tmp_path):
    agent = DDPG(Reach(), seed=17, dtype_policy="mixed_bfloat16", **FAST).learn(250)
    policies = {layer.name: layer.dtype_policy.name for layer in agent.critic.layers}
    assert policies["hidden_0"] == "float32" and policies["hidden_1"] == "mixed_bfloat16"
    assert policies["q_value"] == "float32" and agent.critic.outputs[0].dtype == "float32"
    assert not agent._acting.in_numpy  # numpy's float32 arithmetic is not bfloat16's: Keras acts
    agent.save(tmp_path / "bf16")
    obs = np.random.default_rng(8).uniform(-1, 1, (6, 3)).astype(np.float32)
    actor = keras.saving.load_model(tmp_path / "bf16" / "actor.keras", safe_mode=True)
    # bfloat16 keeps 8 bits of mantissa and Keras' eager call fuses its products otherwise than the traced
    # graph that acts: equal to bfloat16's precision, not bit for bit (float32 models are, tested above)
    np.testing.assert_allclose(actor(obs).numpy(), agent.predict(obs), rtol=1e-2, atol=1e-2)
    assert_same_agent(agent, DDPG.load(tmp_path / "bf16", env=Reach()))

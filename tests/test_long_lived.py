"""Agents in a long-lived process (a notebook, a hand-rolled sweep): what one agent leaves behind for the
user's own code and for the agents built after it."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import keras
import numpy as np
import pytest
import tensorflow as tf

from agents import DQN, TD3, ActorCritic, load_agent


def test_building_and_loading_a_deep_agent_leaves_tensorflow_and_keras_streams_alone(tmp_path) -> None:
    """Keras' set_random_seed, which a deep agent's build calls, also reseeds TensorFlow and drops Keras'
    global seed generator: after `keras.utils.set_random_seed(1)` the user's unseeded `tf.random` and
    `keras.random` draws came out otherwise once an agent was built, and unrepeatable with seed=None."""

    def draws() -> list[float]:
        return [
            float(tf.random.uniform(())),
            float(keras.random.uniform(())),
            float(tf.random.normal((2,))[1]),
        ]

    keras.utils.set_random_seed(1)
    expected = draws() + draws()
    keras.utils.set_random_seed(1)
    got = draws()
    DQN("CartPole-v1", learning_starts=10).learn(20).save(tmp_path / "dqn")  # seed=None: fresh entropy
    load_agent(tmp_path / "dqn")
    DQN("CartPole-v1", seed=4)
    assert got + draws() == expected


def test_restoring_the_users_streams_leaves_the_agents_own_results_as_they_were() -> None:
    """The agent's seed still decides everything: the same seed gives the same weights and returns whatever
    the user seeded or drew before."""

    def trained() -> tuple[list[np.ndarray], list[float]]:
        agent = DQN("CartPole-v1", seed=3, learning_starts=50).learn(300)
        return agent.q_network.get_weights(), agent.episode_returns

    first = trained()
    keras.utils.set_random_seed(9)
    [tf.random.uniform(()) for _ in range(3)]
    keras.random.normal((4,))
    second = trained()
    assert first[1] == second[1]
    assert all(np.array_equal(a, b) for a, b in zip(first[0], second[0], strict=True))


def test_a_global_mixed_precision_policy_keeps_discrete_observations_apart() -> None:
    """A notebook that set `keras.mixed_precision.set_global_policy("mixed_bfloat16")` for its own models:
    the observation's one-hot layers took the global policy, and a bfloat16 index is exact only to 256, so
    Taxi-v4's state 257 was encoded as 256 (and 499 as 498), in acting and in every update."""
    keras.mixed_precision.set_global_policy("mixed_bfloat16")
    try:
        states = np.array([256, 257, 498, 499])
        for agent in (DQN("Taxi-v4", seed=0), ActorCritic("Taxi-v4", seed=0)):
            model = agent.q_network if isinstance(agent, DQN) else agent.critic
            for out in (model.predict(states, verbose=0), np.asarray(model(states))):
                assert not np.array_equal(out[0], out[1]) and not np.array_equal(out[2], out[3])
    finally:
        keras.mixed_precision.set_global_policy("float32")


def test_td3_of_dtype_policy_float32_computes_in_float32_under_a_global_mixed_policy() -> None:
    """dtype_policy="float32" (DDPG's and TD3's default) under a notebook's global mixed_bfloat16: the
    critic's action scaling and its [observation, action] concatenation took the global policy, so the
    critic saw its inputs rounded to bfloat16 (Q about 0.1% off) though every hidden layer was float32."""
    obs = np.array([[0.3, -0.95, 7.77], [-0.6, 0.8, -3.1]], np.float32)
    actions = np.array([[1.234], [-0.517]], np.float32)
    env = gym.wrappers.ReshapeObservation(gym.make("Pendulum-v1"), (3, 1))  # a Flatten first

    def q_values() -> list[np.ndarray]:
        agent, shaped = TD3(env, seed=2, hidden=[16, 16]), obs.reshape(-1, 3, 1)
        return [np.asarray(c([shaped, actions])) for c in agent.critics] + [agent.predict(shaped)]

    _equal_under(q_values, lambda: keras.mixed_precision.set_global_policy("mixed_bfloat16"))


class _Offset(gym.ObservationWrapper):
    """CartPole seen by a sensor reading about 100: what observation normalisation is for."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)

    def observation(self, obs: np.ndarray) -> np.ndarray:
        return (obs + 100.0).astype(np.float32)


def test_observation_normalisation_is_float32_under_a_global_mixed_policy() -> None:
    """normalize_observations=True under a notebook's global mixed_bfloat16: (x - mean) / std was computed
    in bfloat16, where 100.05 is 100.0, so an observation half a deviation above a mean of 100 normalised to
    anything from 0 to 1.06 instead of 0.5, and the networks learned from noise."""
    keras.mixed_precision.set_global_policy("mixed_bfloat16")
    try:
        agent = ActorCritic(_Offset(gym.make("CartPole-v1")), seed=0, normalize_observations=True)
    finally:
        keras.mixed_precision.set_global_policy("float32")
    agent.obs_moments.mean = np.array([100.0, 100.07, 99.97, 99.83])
    agent.obs_moments.var = np.array([0.01, 0.2, 0.003, 0.3])
    agent.obs_moments.write_into([agent.actor, agent.critic])
    obs = (agent.obs_moments.mean + 0.5 * np.sqrt(agent.obs_moments.var))[None].astype(np.float32)
    for model in (agent.actor, agent.critic):
        normalised = keras.Model(model.inputs, model.get_layer("obs_clip_out").output)
        np.testing.assert_allclose(np.asarray(normalised.predict(obs, verbose=0), np.float32), 0.5, atol=1e-3)


def test_deep_agents_train_as_in_float32_under_a_users_floatx_float64() -> None:
    """A notebook that set `keras.config.set_floatx("float64")`: ActorCritic's and DQN's hidden layers took
    float64 weights beside their float32 outputs, and the first update failed deep in TensorFlow ("Input 'y'
    of 'Mul' Op has type float64 that does not match type float32"). They are float32 networks: the same
    seed trains to the same weights as under float32."""

    def trained() -> list[np.ndarray]:
        ac = ActorCritic("CartPole-v1", seed=1).learn(200)
        dqn = DQN("CartPole-v1", seed=1, learning_starts=50).learn(200)
        return [*ac.actor.get_weights(), *ac.critic.get_weights(), *dqn.q_network.get_weights()]

    _equal_under(trained, lambda: keras.config.set_floatx("float64"))


def test_a_user_network_of_float64_weights_is_refused_by_name() -> None:
    """A user's build_q_network under floatx float64, ending in a float32 layer as the error on its output
    asks: refused when the agent is built, naming the weight, not as a dtype clash inside the first update."""

    class Float64Torso(DQN):
        def build_q_network(self) -> keras.Model:
            inputs = keras.Input((4,))
            x = keras.layers.Dense(8, activation="relu", dtype="float64")(inputs)
            return keras.Model(inputs, keras.layers.Dense(2, dtype="float32")(x))

    with pytest.raises(ValueError, match=r"float64 weights.*dtype='float32'"):
        Float64Torso("CartPole-v1", seed=0)


def _equal_under(compute: Callable[[], list[np.ndarray]], set_global: Callable[[], None]) -> None:
    """`compute()` gives the same arrays, bit for bit, after `set_global()` (a user's global Keras setting)
    as before it; the settings go back to Keras' float32 defaults after."""
    expected = compute()
    set_global()
    try:
        got = compute()
    finally:
        keras.mixed_precision.set_global_policy("float32")
        keras.config.set_floatx("float32")
    for a, b in zip(expected, got, strict=True):
        np.testing.assert_array_equal(a, b)

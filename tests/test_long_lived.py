"""Agents in a long-lived process (a notebook, a hand-rolled sweep): what one agent leaves behind for the
user's own code and for the agents built after it."""

from __future__ import annotations

import keras
import numpy as np
import tensorflow as tf

from agents import DQN, load_agent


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

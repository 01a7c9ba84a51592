"""Any keras.Model a build_* method returns acts exactly as that model does, and old saves still load.

Acting goes through a numpy copy of the model only when the copy provably reproduces it; every other model
runs through Keras itself. Either way the agent's actions must be the model's: checked here against
`model(x, training=False)` to 1e-5 on a batch, after some training, for every kind of model a user writes.
"""

from __future__ import annotations

import json
from pathlib import Path

import keras
import numpy as np
import pytest

from agents import load_agent
from agents.deep.actor_critic import ActorCritic
from agents.deep.dqn import DQN

OLD_SAVES = Path(__file__).parent / "data" / "saves_v0_1"
"""Saves written by version 0.1 (commit 67f55de, save format 1) with what they predicted then."""


def body(kind: str, inputs: keras.KerasTensor, x: keras.KerasTensor, n_out: int) -> keras.KerasTensor:
    """The network between the features and the output, in one of the shapes users build."""
    if kind == "branches":  # two heads, concatenated
        a = keras.layers.Dense(16, activation="tanh")(x)
        b = keras.layers.Dense(16, activation="relu")(x)
        return keras.layers.Dense(n_out)(keras.layers.Concatenate()([a, b]))
    if kind == "skip":  # a residual connection
        h = keras.layers.Dense(16, activation="relu")(x)
        h = keras.layers.Add()([h, keras.layers.Dense(16)(h)])
        return keras.layers.Dense(n_out)(h)
    if kind == "layer_norm":
        h = keras.layers.Dense(16)(x)
        h = keras.layers.LayerNormalization()(h)
        return keras.layers.Dense(n_out)(keras.layers.Activation("tanh")(h))
    if kind == "dropout":  # inactive when acting
        h = keras.layers.Dense(16, activation="relu")(x)
        return keras.layers.Dense(n_out)(keras.layers.Dropout(0.5)(h))
    if kind == "activation_layers":  # activations as layers and as callable objects
        h = keras.layers.Dense(16, activation=keras.activations.get("relu"))(x)
        h = keras.layers.Dense(16, activation=keras.layers.ReLU())(h)
        h = keras.layers.ReLU()(keras.layers.Dense(16)(h))
        return keras.layers.Dense(n_out)(keras.layers.Activation("swish")(h))
    raise ValueError(kind)


KINDS = ["functional", "sequential", "branches", "skip", "layer_norm", "dropout", "activation_layers"]
IN_NUMPY = {"functional": True, "sequential": True, "layer_norm": True, "dropout": True}
"""The kinds the numpy copy reproduces (chains of known layers); the others must run through Keras."""


def model_of(agent, kind: str, n_out: int, name: str) -> keras.Model:
    if kind == "functional":
        inputs = keras.Input(agent.observation_space.shape)
        h = keras.layers.Dense(32, activation="tanh")(inputs)
        return keras.Model(inputs, keras.layers.Dense(n_out)(h), name=name)
    if kind == "sequential":
        layers = [keras.Input(agent.observation_space.shape), keras.layers.Dense(32, activation="relu")]
        return keras.Sequential([*layers, keras.layers.Dense(n_out)], name=name)
    inputs = keras.Input(agent.observation_space.shape)
    return keras.Model(inputs, body(kind, inputs, inputs, n_out), name=name)


def make(agent_cls, kind: str, env: str, **hyperparameters):
    """A subclass whose acting network is of this kind."""

    def build_actor(self) -> keras.Model:
        n_out = int(self.action_space.n) if self.discrete_actions else int(self.action_space.shape[0])
        return model_of(self, kind, n_out, "actor")

    def build_q_network(self) -> keras.Model:
        return model_of(self, kind, int(self.action_space.n), "q_network")

    method = (
        {"build_actor": build_actor} if agent_cls is ActorCritic else {"build_q_network": build_q_network}
    )
    sub = type(f"{kind.title().replace('_', '')}{agent_cls.__name__}", (agent_cls,), method)
    return sub(env, seed=0, **hyperparameters)


def batch(space, n: int = 33) -> np.ndarray:
    return np.random.default_rng(1).uniform(-1, 1, (n, *space.shape)).astype(np.float32)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("case", ["actor-critic discrete", "actor-critic box", "dqn"])
def test_the_agent_acts_exactly_as_its_model(kind: str, case: str) -> None:
    if case == "dqn":
        agent = make(DQN, kind, "CartPole-v1", learning_starts=50, train_freq=2, buffer_size=500)
        model, fast = agent.q_network, agent._acting
    else:
        env = "CartPole-v1" if case == "actor-critic discrete" else "Pendulum-v1"
        agent = make(ActorCritic, kind, env, n_envs=2, n_steps=5, actor_learning_rate=0.01)
        model, fast = agent.actor, agent._policy
    before = [w.copy() for w in model.get_weights()]
    agent.learn(200)
    assert any(not np.array_equal(a, b) for a, b in zip(before, model.get_weights(), strict=True))
    assert fast.in_numpy == IN_NUMPY.get(kind, False)
    x = batch(agent.observation_space)
    expected = model(x, training=False).numpy()
    np.testing.assert_allclose(fast(x), expected, rtol=1e-5, atol=1e-5)
    actions = agent.predict(x)
    if case == "actor-critic box":
        low, high = agent.action_space.low, agent.action_space.high
        np.testing.assert_allclose(actions, np.clip(expected, low, high), rtol=1e-5, atol=1e-5)
    else:
        np.testing.assert_array_equal(actions, np.argmax(expected, axis=1))


def test_layers_of_equal_shape_start_with_different_weights() -> None:
    ac = ActorCritic("CartPole-v1", seed=0, hidden=(32, 32, 32))
    kernels = {
        f"actor/{layer.name}": layer.kernel.numpy() for layer in ac.actor.layers if "hidden" in layer.name
    }
    kernels.update(
        {f"critic/{layer.name}": layer.kernel.numpy() for layer in ac.critic.layers if "hidden" in layer.name}
    )
    dqn = DQN("CartPole-v1", seed=0, hidden=(32, 32, 32))
    kernels.update(
        {
            f"dqn/{layer.name}": layer.kernel.numpy()
            for layer in dqn.q_network.layers
            if "hidden" in layer.name
        }
    )
    square = {name: k for name, k in kernels.items() if k.shape == (32, 32)}
    assert len(square) == 6
    names = sorted(square)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            assert not np.allclose(square[a], square[b]), (a, b)


@pytest.mark.parametrize("name", sorted(p.name for p in OLD_SAVES.iterdir() if p.is_dir()))
def test_saves_written_by_version_0_1_still_load_and_train(name: str, tmp_path: Path) -> None:
    expected = json.loads((OLD_SAVES / "expected.json").read_text())[name]
    agent = load_agent(OLD_SAVES / name)
    assert type(agent).__name__ == expected["class"]
    assert agent.num_timesteps == expected["num_timesteps"]
    assert len(agent.episode_returns) == expected["n_episodes"]
    obs = np.asarray(
        expected["obs"], agent.observation_space.dtype if agent.observation_space.shape else np.int64
    )
    np.testing.assert_allclose(agent.predict(obs), np.asarray(expected["actions"]), rtol=1e-5, atol=1e-5)
    agent.learn(100)
    agent.save(tmp_path / "again")  # in today's format
    again = load_agent(tmp_path / "again")
    assert again.num_timesteps == agent.num_timesteps
    np.testing.assert_array_equal(again.predict(obs), agent.predict(obs))


def test_a_critic_with_swapped_inputs_or_a_subclassed_model_is_refused_naming_the_fix() -> None:
    from agents import DDPG

    class Swapped(DDPG):
        def build_critic(self) -> keras.Model:
            obs, act = keras.Input(self.observation_space.shape), keras.Input(self.action_space.shape)
            joined = keras.layers.Concatenate()([obs, act])
            return keras.Model([act, obs], keras.layers.Dense(1)(joined))

    with pytest.raises(ValueError, match=r"shapes \[\(1,\), \(3,\)\]; expected \[observations, actions\]"):
        Swapped("Pendulum-v1", seed=0)

    class Subclassed(keras.Model):
        def __init__(self) -> None:
            super().__init__()
            self.out = keras.layers.Dense(2)

        def call(self, x):
            return self.out(x)

    class SubclassedDQN(DQN):
        def build_q_network(self) -> keras.Model:
            return Subclassed()

    with pytest.raises(ValueError, match=r"no defined inputs: build it functionally, keras.Model\(inputs"):
        SubclassedDQN("CartPole-v1", seed=0)


@pytest.mark.parametrize("name", ["actor-critic", "dqn", "ddpg"])
def test_predict_follows_weights_a_user_sets_on_the_model(name: str, tmp_path: Path) -> None:
    """set_weights, load_weights, assign and fit on the acting network reach predict (the numpy copy is read
    again), as they reach `model(x)`: the copy used to keep the weights of the last update."""
    from agents import DDPG

    cls, env = {"actor-critic": (ActorCritic, "CartPole-v1"), "dqn": (DQN, "CartPole-v1")}.get(
        name, (DDPG, "Pendulum-v1")
    )
    agent, other, third = (cls(env, seed=seed) for seed in (0, 1, 2))
    model, source, file_source = (a.q_network if cls is DQN else a.actor for a in (agent, other, third))
    x = batch(agent.observation_space, 200)
    before = agent.predict(x)
    assert (agent._acting if cls is not ActorCritic else agent._policy).in_numpy
    assert not np.array_equal(other.predict(x), before)  # so the checks below can fail
    model.set_weights(source.get_weights())
    np.testing.assert_array_equal(agent.predict(x), other.predict(x))
    file_source.save_weights(tmp_path / "third.weights.h5")
    model.load_weights(tmp_path / "third.weights.h5")
    np.testing.assert_array_equal(agent.predict(x), third.predict(x))
    dense = [layer for layer in model.layers if isinstance(layer, keras.layers.Dense)][-1]
    dense.bias.assign(dense.bias + 0.5)
    model.compile(optimizer=keras.optimizers.SGD(0.5), loss="mse")
    model.fit(x, source(x).numpy(), epochs=3, verbose=0)  # Keras' own training, in graphs of its own
    expected = model(x, training=False).numpy()
    if cls is DDPG:
        low, high = agent.action_space.low, agent.action_space.high
        np.testing.assert_allclose(agent.predict(x), np.clip(expected, low, high), rtol=1e-5, atol=1e-6)
    else:
        np.testing.assert_array_equal(agent.predict(x), np.argmax(expected, axis=1))


def test_training_explores_with_the_weights_a_user_set() -> None:
    """Greedy DQN before its first update acts on the Q-network as the user set it (action 1 best)."""
    agent = DQN("CartPole-v1", seed=0, epsilon_start=0.0, epsilon_end=0.0, learning_starts=1000)
    head = agent.q_network.get_layer("q_values")
    assert (agent.predict(batch(agent.observation_space)) == 0).any()  # not already always 1
    head.set_weights([np.zeros_like(head.kernel.numpy()), np.array([0.0, 1.0], np.float32)])
    agent.learn(60)
    np.testing.assert_array_equal(agent.replay_buffer.actions[:60], 1)


def test_assigning_another_model_to_a_network_attribute_is_refused_naming_the_fix() -> None:
    """`agent.actor = model` used to be taken silently and ignored: predict and the updates kept the model the
    agent was built with (its traced update, optimiser and numpy copy)."""
    from agents import TD3

    agent, other = ActorCritic("CartPole-v1", seed=0), ActorCritic("CartPole-v1", seed=1)
    fix = r"copy weights in with agent.actor.set_weights\(model.get_weights\(\)\)"
    with pytest.raises(AttributeError, match=rf"ActorCritic.actor cannot be replaced .*{fix}"):
        agent.actor = other.actor
    agent.actor = agent.actor  # the model it has: nothing to refuse
    with pytest.raises(AttributeError, match=r"DQN.q_network cannot be replaced"):
        DQN("CartPole-v1", seed=0).q_network = other.critic
    td3 = TD3("Pendulum-v1", seed=0)
    with pytest.raises(AttributeError, match=r"TD3.critic_2 cannot be replaced"):
        td3.critic_2 = td3.critic
    assert td3.critics == [td3.critic, td3.critic_2] and td3.critic is not td3.critic_2


def test_gsde_exploration_follows_a_fit_of_the_actor() -> None:
    """gSDE's noise is drawn from the actor's last features, a numpy copy of their own: set_weights reached
    it, but `agent.actor.fit` marked only the actor's copy stale, so exploration (and stochastic predict)
    kept the features of the last update."""
    agent = ActorCritic("Pendulum-v1", seed=0, use_sde=True, n_envs=2, n_steps=5)
    assert agent._features.in_numpy
    x = batch(agent.observation_space, 64)
    agent.actor.compile(optimizer=keras.optimizers.SGD(0.5), loss="mse")
    agent.actor.fit(x, np.full((64, 1), 5.0, np.float32), epochs=3, verbose=0)
    features = agent._actor_with_features(x, training=False)[0].numpy()
    np.testing.assert_allclose(agent._features(x), features, rtol=1e-5, atol=1e-6)

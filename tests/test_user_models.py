"""A user's own Keras model: the agent acts and learns exactly as that model does, or refuses it by name.

The cases here are the ones an audit of user models found wrong (2026-12-25): preprocessing layers in a
target network, weight constraints under the fused Adam step, twins sharing a layer, and models that were
accepted but could not work (a softmax actor, an index input of shape (1,), a Lambda layer).
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import keras
import numpy as np
import pytest

from agents import DDPG, DQN, TD3, ActorCritic

DATA = (np.random.default_rng(0).normal(size=(500, 4)) * [1, 2, 0.2, 2] + [5, -3, 1, 2]).astype(np.float32)


class NormalizedDQN(DQN):
    def build_q_network(self) -> keras.Model:
        norm = keras.layers.Normalization()
        norm.adapt(DATA)
        inputs = keras.Input((4,))
        hidden = keras.layers.Dense(16, activation="relu")(norm(inputs))
        return keras.Model(inputs, keras.layers.Dense(2)(hidden), name="q_network")


def test_a_target_network_normalizes_as_the_online_one(tmp_path):
    agent = NormalizedDQN("CartPole-v1", seed=0, learning_starts=50, target_update_interval=100).learn(200)
    x = DATA[:64]  # just after a hard sync at step 200: the target is the online network
    np.testing.assert_array_equal(agent.q_network(x), agent.target_q_network(x))
    agent.save(tmp_path / "s")
    loaded = NormalizedDQN.load(tmp_path / "s")
    np.testing.assert_array_equal(loaded.target_q_network(x), agent.target_q_network(x))


def test_a_lookup_layer_reaches_the_target_network():
    class LookupDQN(DQN):
        def build_q_network(self) -> keras.Model:
            lookup = keras.layers.IntegerLookup(output_mode="one_hot")
            lookup.adapt(np.arange(16))
            inputs = keras.Input(shape=(), dtype="int64")
            return keras.Model(inputs, keras.layers.Dense(4)(lookup(inputs)), name="q_network")

    agent = LookupDQN("FrozenLake-v1", seed=0, learning_starts=20, target_update_interval=50).learn(100)
    states = np.arange(16)
    np.testing.assert_array_equal(agent.q_network(states), agent.target_q_network(states))


def test_a_weight_constraint_holds_under_the_fused_adam_step():
    class NonNegativeActor(ActorCritic):
        def build_actor(self) -> keras.Model:
            inputs = keras.Input((4,))
            hidden = keras.layers.Dense(8, "tanh", kernel_constraint=keras.constraints.NonNeg())(inputs)
            return keras.Model(inputs, keras.layers.Dense(2)(hidden), name="actor")

    agent = NonNegativeActor("CartPole-v1", seed=0, optimizer="adam", n_envs=2, n_steps=5)
    constrained = agent.actor.layers[1].kernel
    assert constrained.numpy().min() < 0  # Glorot's start: the constraint applies after a step
    agent.learn(100)
    assert constrained.numpy().min() >= 0.0
    np.testing.assert_array_equal(agent.predict(DATA[:8]), np.argmax(agent.actor(DATA[:8]), -1))


def test_twins_that_share_an_encoder_step_it_once_an_update():
    class SharedTD3(TD3):
        def build_critic(self) -> keras.Model:
            if not hasattr(self, "_encoder"):
                self._encoder = keras.layers.Dense(8, activation="relu", name="encoder")
            obs, act = keras.Input((3,)), keras.Input((1,))
            x = self._encoder(keras.layers.Concatenate()([obs, act]))
            return keras.Model([obs, act], keras.layers.Dense(1)(x))

    agent = SharedTD3("Pendulum-v1", seed=0, learning_starts=10, batch_size=8, hidden=[8])
    variables = agent.optimizers["critic_optimizer"][1]
    assert len(variables) == len({id(v) for v in variables}) == 6  # encoder 2, two heads 2 each
    before = agent._encoder.kernel.numpy()
    agent.learn(11)  # one update: Adam's first step moves every weight by about the learning rate
    step = np.abs(agent._encoder.kernel.numpy() - before).max()
    assert step == pytest.approx(agent.config.learning_rate, rel=1e-3)


def _actor_critic_with(actor: keras.Model, env: str = "CartPole-v1") -> ActorCritic:
    class Custom(ActorCritic):
        def build_actor(self) -> keras.Model:
            return actor

    return Custom(env, seed=0)


def test_models_that_cannot_work_are_refused_by_name():
    inputs = keras.Input((4,))
    softmax = keras.Model(inputs, keras.layers.Dense(2, activation="softmax")(inputs))
    with pytest.raises(ValueError, match="ends in a softmax: it must give logits"):
        _actor_critic_with(softmax)
    layer = keras.Model(inputs, keras.layers.Softmax()(keras.layers.Dense(2)(inputs)))
    with pytest.raises(ValueError, match="ends in a softmax"):
        _actor_critic_with(layer)
    head = keras.Sequential([keras.Input((4,)), keras.layers.Dense(2, activation="softmax")])
    with pytest.raises(ValueError, match="ends in a softmax"):  # inside a nested model
        _actor_critic_with(keras.Model(inputs, head(inputs)))
    index = keras.Input((1,), dtype="int64")  # Keras' Embedding idiom: the agent feeds shape (batch,)
    embedded = keras.layers.Flatten()(keras.layers.Embedding(16, 4)(index))
    with pytest.raises(ValueError, match=r"keras.Input\(shape=\(\), dtype='int64'\)"):
        _actor_critic_with(keras.Model(index, keras.layers.Dense(4)(embedded)), "FrozenLake-v1")
    lam = keras.Model(inputs, keras.layers.Dense(2)(keras.layers.Lambda(lambda x: 2.0 * x)(inputs)))
    with pytest.raises(ValueError, match="is a Lambda, which keras.saving.load_model refuses"):
        _actor_critic_with(lam)

    class LambdaDQN(DQN):
        def build_q_network(self) -> keras.Model:
            return lam

    with pytest.raises(ValueError, match="is a Lambda"):
        LambdaDQN("CartPole-v1", seed=0)
    scalar = gym.wrappers.TransformObservation(
        gym.make("CartPole-v1"), lambda o: np.float32(o[0]), gym.spaces.Box(-5.0, 5.0, ())
    )
    with pytest.raises(ValueError, match=r"needs a Box \(shape \(n,\) or more, n >= 1\) observation space"):
        DQN(scalar, seed=0)


def test_the_default_networks_work_under_a_global_mixed_precision_policy():
    keras.mixed_precision.set_global_policy("mixed_bfloat16")
    try:
        for agent in (
            ActorCritic("CartPole-v1", seed=0),
            DQN("CartPole-v1", seed=0),
            TD3("Pendulum-v1", seed=0),
        ):
            agent.learn(16)
            assert agent.predict(agent.observation_space.sample()) in agent.action_space
    finally:
        keras.mixed_precision.set_global_policy("float32")


def test_an_actor_saved_with_a_clip_calls_without_warnings(tmp_path):
    class LinearTD3(TD3):
        def build_actor(self) -> keras.Model:
            inputs = keras.Input((3,))
            return keras.Model(inputs, keras.layers.Dense(1)(inputs), name="actor")

    agent = LinearTD3("Pendulum-v1", seed=0, learning_starts=10, batch_size=8).learn(12)
    agent.save(tmp_path / "s")
    plain = keras.saving.load_model(tmp_path / "s" / "actor.keras")
    loaded = LinearTD3.load(tmp_path / "s")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # Keras' "structure of inputs doesn't match" for a list of one input
        plain(DATA[:2, :3])
        loaded.actor(DATA[:2, :3])


def test_an_unbounded_ddpg_actor_bootstraps_from_actions_within_the_bounds():
    from agents import DDPG

    class LinearDDPG(DDPG):
        def build_actor(self) -> keras.Model:
            inputs = keras.Input((3,))
            out = keras.layers.Dense(
                1, kernel_initializer="zeros", bias_initializer=keras.initializers.Constant(10.0)
            )
            return keras.Model(inputs, out(inputs), name="actor")

    agent = LinearDDPG("Pendulum-v1", seed=0)  # the target actor says 10 everywhere; the bounds are +-2
    next_obs = DATA[:4, :3]
    q_at_bound = agent.target_networks["critic"]([next_obs, np.full((4, 1), 2.0, np.float32)])[:, 0]
    y = agent.td_targets(np.zeros(4, np.float32), next_obs, np.zeros(4, np.float32))
    np.testing.assert_allclose(y, agent.config.gamma * q_at_bound.numpy(), rtol=1e-6)


class HalfPrecisionDQN(DQN):
    """keras.io's mixed precision: float16 hidden layers, a float32 head begun near 0 (keras.io's DDPG)."""

    def build_q_network(self) -> keras.Model:
        obs = keras.Input((4,))
        x = keras.layers.Dense(32, activation="relu", dtype="mixed_float16")(obs)
        small = keras.initializers.RandomUniform(-0.003, 0.003, seed=0)
        return keras.Model(obs, keras.layers.Dense(2, kernel_initializer=small, dtype="float32")(x))


def test_a_float16_layer_acts_through_the_model_not_numpy() -> None:
    """float32 numpy passed the one-time check on a fresh float16 network, then drifted from it as it
    learned (1e-2 in Q), and a load of the same weights, failing the check, acted otherwise."""
    agent = HalfPrecisionDQN("CartPole-v1", seed=0)
    assert not agent._acting.in_numpy
    x = np.random.default_rng(0).normal(size=(5, 4)).astype(np.float32)
    assert np.array_equal(agent.predict(x), np.argmax(np.asarray(agent.q_network(x)), axis=1))


class NestedSubclassDQN(DQN):
    def build_q_network(self) -> keras.Model:
        class Head(keras.Model):
            def __init__(self) -> None:
                super().__init__()
                self.dense = keras.layers.Dense(2)

            def call(self, x):
                return self.dense(x)

        obs = keras.Input((4,))
        return keras.Model(obs, Head()(keras.layers.Dense(8)(obs)))


def test_a_subclassed_model_inside_a_functional_one_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="the Q-network holds a subclassed Head: build it functionally"):
        NestedSubclassDQN("CartPole-v1", seed=0)


class SeqActor(ActorCritic):
    def build_actor(self) -> keras.Model:
        layers = [keras.Input(shape=(3,)), keras.layers.Dense(16, activation="tanh"), keras.layers.Dense(1)]
        return keras.Sequential(layers)


class WideActor(ActorCritic):  # the README's subclass, for Pendulum's Box actions
    def build_actor(self) -> keras.Model:
        inputs, x = self.observation_input()
        x = keras.layers.Dense(16, activation="relu")(x)
        return keras.Model(inputs, keras.layers.Dense(self.action_space.shape[0])(x))


def test_normalize_observations_refuses_a_model_that_would_see_raw_observations() -> None:
    """The option normalises inside models built on observation_input(); a model of the user's own without
    that layer was accepted, and acted on raw observations while the critic and `hyperparameters` said not."""
    refused = r"normalize_observations=True, but the actor has no 'obs_norm' layer, so it would see raw"
    fix = r"build it on self.observation_input\(\), or pass normalize_observations=False"
    with pytest.raises(ValueError, match=f"{refused} observations: {fix}"):
        SeqActor("Pendulum-v1", seed=900, normalize_observations=True)

    class RawCritic(ActorCritic):
        def build_critic(self) -> keras.Model:
            inputs = keras.Input((3,))
            return keras.Model(inputs, keras.layers.Dense(1)(keras.layers.Dense(8)(inputs)))

    with pytest.raises(ValueError, match="but the critic has no 'obs_norm' layer"):
        RawCritic("Pendulum-v1", seed=901, normalize_observations=True)
    SeqActor("Pendulum-v1", seed=902)  # without the option it is the user's to normalise
    agent = WideActor("Pendulum-v1", seed=903, n_envs=2, n_steps=5, normalize_observations=True).learn(20)
    norm = agent.actor.get_layer("obs_norm")  # the statistics reach the user's actor too
    np.testing.assert_allclose(norm.moving_mean.numpy(), agent.obs_moments.mean, rtol=1e-6)
    assert agent.obs_moments.count == 20


class WrongLogits(ActorCritic):
    def build_actor(self) -> keras.Model:
        inputs, x = self.observation_input()
        return keras.Model(inputs, keras.layers.Dense(3)(x))


def _on_input(cls: type, method: str, shape: tuple[int, ...], n_out: int) -> type:
    """`cls` with `method` building a model on keras.Input(shape) (a critic of DDPG's also takes actions)."""

    def build(self) -> keras.Model:
        obs = keras.Input(shape)
        if method == "build_critic" and cls in (DDPG, TD3):
            act = keras.Input(self.action_space.shape)
            return keras.Model([obs, act], keras.layers.Dense(1)(keras.layers.Concatenate()([obs, act])))
        return keras.Model(obs, keras.layers.Dense(n_out)(obs))

    return type(f"Own{cls.__name__}", (cls,), {method: build})


@pytest.mark.parametrize(
    ("agent", "env", "message"),
    [
        (WrongLogits, "CartPole-v1", r"the actor outputs shape \(None, 3\), expected \(None, 2\)"),
        (_on_input(ActorCritic, "build_actor", (5,), 2), "CartPole-v1", r"the actor takes inputs of shape"),
        (_on_input(ActorCritic, "build_critic", (5,), 1), "CartPole-v1", r"the critic takes inputs of shape"),
        (_on_input(DQN, "build_q_network", (5,), 2), "CartPole-v1", r"the Q-network takes inputs of shape"),
        (_on_input(DDPG, "build_actor", (5,), 1), "Pendulum-v1", r"the actor takes inputs of shape"),
        (
            _on_input(TD3, "build_critic", (5,), 1),
            "Pendulum-v1",
            r"takes inputs of shapes \[\(5,\), \(1,\)\]",
        ),
    ],
)
def test_a_model_that_does_not_fit_the_env_is_refused_naming_both_shapes(agent, env, message) -> None:
    """An input misfit came as Keras's own error about a probe batch (shape (7, 4)), an ActorCritic output
    misfit without the shape given."""
    env_shape = gym.make(env).observation_space.shape
    if message.endswith("inputs of shape"):
        message += rf" \(5,\), the env's observations have shape \({env_shape[0]},\)"
    with pytest.raises(ValueError, match=message):
        agent(env, seed=904)


@pytest.mark.parametrize("initializer", ["one instance", "seeded"])
def test_td3_refuses_twin_critics_that_start_identical(initializer: str) -> None:
    """Keras 3 repeats an initializer instance's values: a build_critic with a seeded initializer, or one
    instance made once, made both twins the same network, which then trained as one (TD3 became DDPG)."""
    shared = keras.initializers.GlorotUniform()

    class RepeatingTD3(TD3):
        def build_critic(self) -> keras.Model:
            init = shared if initializer == "one instance" else keras.initializers.GlorotUniform(seed=1)
            obs, act = keras.Input((3,)), keras.Input((1,))
            x = keras.layers.Dense(8, activation="relu", kernel_initializer=init)(
                keras.layers.Concatenate()([obs, act])
            )
            return keras.Model([obs, act], keras.layers.Dense(1, kernel_initializer=init)(x))

    with pytest.raises(ValueError, match="twin critics start with identical weights"):
        RepeatingTD3("Pendulum-v1", seed=0)
    RepeatingDDPG = type("RepeatingDDPG", (DDPG,), {"build_critic": RepeatingTD3.build_critic})
    RepeatingDDPG("Pendulum-v1", seed=0)  # one critic: nothing to tell apart


def test_td3_takes_twin_critics_frozen_whole_that_differ() -> None:
    """Critics trained elsewhere and frozen (model.trainable = False) have no trainable weights to compare:
    the check took them for identical twins and refused them."""

    class FrozenCriticsTD3(TD3):
        def build_critic(self) -> keras.Model:
            critic = super().build_critic()
            critic.trainable = False
            return critic

    agent = FrozenCriticsTD3("Pendulum-v1", seed=0, learning_starts=20, batch_size=8)
    before = [critic.get_weights() for critic in agent.critics]
    agent.learn(40)
    for critic, weights in zip(agent.critics, before, strict=True):
        assert all(np.array_equal(a, b) for a, b in zip(critic.get_weights(), weights, strict=True))


@pytest.mark.parametrize("cls", [ActorCritic, DQN, DDPG])
def test_a_model_giving_a_dict_of_one_output_is_refused_by_name(cls: type) -> None:
    """keras.Model(inputs, {"q": tensor}) passed the one-output check, then failed inside the first update
    (DQN: TypeError from tf.reduce_max) or acting (ActorCritic: 'dict' object has no attribute 'numpy')."""
    method = {ActorCritic: "build_actor", DQN: "build_q_network", DDPG: "build_critic"}[cls]

    def build(self) -> keras.Model:
        obs = keras.Input(self.observation_space.shape)
        if cls is DDPG:
            act = keras.Input(self.action_space.shape)
            return keras.Model(
                [obs, act], {"q": keras.layers.Dense(1)(keras.layers.Concatenate()([obs, act]))}
            )
        return keras.Model(obs, {"out": keras.layers.Dense(int(self.action_space.n))(obs)})

    env = "Pendulum-v1" if cls is DDPG else "CartPole-v1"
    with pytest.raises(
        ValueError, match=r"gives a dict of one output: keras.Model\(inputs, the tensor itself\)"
    ):
        type(f"Dict{cls.__name__}", (cls,), {method: build})(env, seed=0)

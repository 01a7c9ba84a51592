"""What a deep agent's load restores: networks, optimiser slots and counters, episode history, random
generators, observation statistics and the replay buffer; two loads of one save then train alike."""

from __future__ import annotations

import keras
import numpy as np
import pytest
from small_agents import build

from agents import DDPG, DQN, TD3, ActorCritic


def optimizers(agent: ActorCritic | DQN) -> list[keras.optimizers.Optimizer]:
    if isinstance(agent, ActorCritic):
        return [agent.actor_optimizer, agent.critic_optimizer]
    return [agent.optimizer]


def optimizer_state(agent: ActorCritic | DQN) -> list[np.ndarray]:
    """Every variable of every optimiser: iteration count, learning rate, slots."""
    return [v.numpy() for optimizer in optimizers(agent) for v in optimizer.variables]


def assert_same(a: list[np.ndarray], b: list[np.ndarray]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize(
    ("agent", "extra", "updates"),
    [
        ("ActorCritic", {"normalize_observations": True}, 20),  # 200 steps / (2 envs x 5 steps)
        ("DQN", {}, 40),  # steps 110, 120, ..., 300: 20 blocks of 2
    ],
)
def test_a_load_restores_optimisers_and_counters(tmp_path, agent: str, extra: dict, updates: int) -> None:
    learner = build(agent, seed=1, **extra).learn(200 if agent == "ActorCritic" else 300)
    learner.save(tmp_path / "s")
    loaded = type(learner).load(tmp_path / "s")
    models = ("actor", "critic") if agent == "ActorCritic" else ("q_network", "target_q_network")
    for model in models:
        assert_same(getattr(loaded, model).get_weights(), getattr(learner, model).get_weights())
    assert_same(optimizer_state(loaded), optimizer_state(learner))
    assert [int(o.iterations) for o in optimizers(loaded)] == [updates] * len(optimizers(loaded))
    assert loaded.num_timesteps == learner.num_timesteps
    assert loaded.episode_returns == learner.episode_returns and len(loaded.episode_returns) > 3
    assert loaded.episode_lengths == learner.episode_lengths
    assert loaded.rng.bit_generator.state == learner.rng.bit_generator.state
    assert loaded.predict_rng.bit_generator.state == learner.predict_rng.bit_generator.state
    if agent == "ActorCritic":
        np.testing.assert_array_equal(loaded.obs_moments.mean, learner.obs_moments.mean)
        assert loaded.obs_moments.count == learner.obs_moments.count == 200
    else:
        assert len(loaded.replay_buffer) == len(learner.replay_buffer) == 300
    first, second = type(learner).load(tmp_path / "s"), type(learner).load(tmp_path / "s")
    first.learn(100)
    second.learn(100)
    assert_same(optimizer_state(first), optimizer_state(second))
    assert all(int(o.iterations) > updates for o in optimizers(first))


@pytest.mark.parametrize(
    ("cls", "env", "network", "extra"),
    [
        (ActorCritic, "CartPole-v1", "actor", {"n_envs": 2, "n_steps": 5}),
        (ActorCritic, "Pendulum-v1", "critic", {"n_envs": 2, "n_steps": 5}),
        (DQN, "CartPole-v1", "q_network", {"learning_starts": 20, "batch_size": 8}),
        (DDPG, "Pendulum-v1", "actor", {"learning_starts": 20, "batch_size": 8}),
        (TD3, "Pendulum-v1", "critic_2", {"learning_starts": 20, "batch_size": 8}),
    ],
)
def test_a_layer_frozen_after_the_agent_is_built_stays_frozen_and_its_save_loads(
    tmp_path, cls: type, env: str, network: str, extra: dict
) -> None:
    """Keras' transfer-learning step, `layer.trainable = False` on the agent's network: the save used to fail
    to load ("optimizer state actor/2 is missing or has the wrong shape": the optimiser was built on the
    layer, the load built it without), and ActorCritic stepped the frozen layer all the same."""
    agent = cls(env, seed=0, **extra)
    frozen = getattr(agent, network).get_layer("hidden_0")
    frozen.trainable = False
    start = frozen.kernel.numpy().copy()
    others = getattr(agent, network).trainable_weights
    before = [w.numpy().copy() for w in others]
    agent.learn(60)
    np.testing.assert_array_equal(frozen.kernel.numpy(), start)
    assert any(not np.array_equal(a, w.numpy()) for a, w in zip(before, others, strict=True))  # it trained
    agent.save(tmp_path / "s")
    first, second = cls.load(tmp_path / "s"), cls.load(tmp_path / "s")
    assert not getattr(first, network).get_layer("hidden_0").trainable
    for loaded in (first, second):
        loaded.learn(40)
        np.testing.assert_array_equal(getattr(loaded, network).get_layer("hidden_0").kernel.numpy(), start)
    assert_same(
        first.actor.get_weights() if cls is not DQN else first.q_network.get_weights(),
        second.actor.get_weights() if cls is not DQN else second.q_network.get_weights(),
    )


@pytest.mark.parametrize("network", ["actor", "critic"])
def test_an_actor_critic_network_frozen_whole_stays_frozen_while_the_other_trains(network: str) -> None:
    """`agent.critic.trainable = False` (a critic trained elsewhere) stopped the first update with Keras's
    "not enough values to unpack (expected 2, got 0)"; a frozen actor was stepped all the same."""
    agent = ActorCritic("CartPole-v1", seed=0, n_envs=2, n_steps=5)
    frozen = getattr(agent, network)
    other = agent.critic if network == "actor" else agent.actor
    frozen.trainable = False
    before, other_before = frozen.get_weights(), other.get_weights()
    agent.learn(40)  # 4 updates
    assert_same(frozen.get_weights(), before)
    assert all(not np.array_equal(a, b) for a, b in zip(other.get_weights(), other_before, strict=True))
    assert int(agent.actor_optimizer.iterations) == int(agent.critic_optimizer.iterations) == 4


@pytest.mark.parametrize(
    ("cls", "env", "network", "extra"),
    [
        (ActorCritic, "CartPole-v1", "actor", {"n_envs": 2, "n_steps": 5}),
        (DQN, "CartPole-v1", "q_network", {"learning_starts": 20, "batch_size": 8}),
        (TD3, "Pendulum-v1", "critic", {"learning_starts": 20, "batch_size": 8}),
    ],
)
def test_a_layer_frozen_between_two_learns_is_frozen_from_the_second(
    cls: type, env: str, network: str, extra: dict
) -> None:
    """The update is traced at the first learn(); a freeze after it went unseen (the layer trained on) until a
    save and load. A layer made trainable that was frozen when built has no optimiser state: refused."""
    agent = cls(env, seed=0, **extra).learn(40)
    layer = getattr(agent, network).get_layer("hidden_0")
    layer.trainable = False
    start = layer.kernel.numpy().copy()
    agent.learn(40)
    np.testing.assert_array_equal(layer.kernel.numpy(), start)
    builder = {"actor": "build_actor", "q_network": "build_q_network", "critic": "build_critic"}[network]

    def frozen_when_built(self) -> keras.Model:
        model = getattr(cls, builder)(self)
        model.get_layer("hidden_0").trainable = False
        return model

    fresh = type(f"Frozen{cls.__name__}", (cls,), {builder: frozen_when_built})(env, seed=0, **extra).learn(
        40
    )
    getattr(fresh, network).get_layer("hidden_0").trainable = True
    with pytest.raises(ValueError, match=r"was made trainable after the agent was built"):
        fresh.learn(40)


@pytest.mark.parametrize(
    ("cls", "network", "extra"),
    [
        (ActorCritic, "actor", {"n_envs": 2, "n_steps": 5}),
        (DQN, "q_network", {"learning_starts": 20, "batch_size": 8}),
    ],
)
def test_a_layer_frozen_after_a_learn_that_ended_in_an_error_is_frozen_from_the_next(
    cls: type, network: str, extra: dict
) -> None:
    """The check was armed when a learn() returned: after one ended in an error (Ctrl-C in a notebook, a
    callback's or the env's exception) a layer frozen before the next learn() trained on."""

    def interrupt(agent) -> bool:
        if agent.num_timesteps > 40:
            raise KeyboardInterrupt
        return True

    agent = cls("CartPole-v1", seed=0, **extra)
    with pytest.raises(KeyboardInterrupt):
        agent.learn(1000, callback=interrupt)
    layer = getattr(agent, network).get_layer("hidden_0")
    layer.trainable = False
    start = layer.kernel.numpy().copy()
    agent.learn(60)
    np.testing.assert_array_equal(layer.kernel.numpy(), start)

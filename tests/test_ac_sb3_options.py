"""Options that make our agents step as SB3 does: joint clipping, RMSprop's epsilon, torch init (A2C, DQN),
torch's Adam (DQN)."""

from __future__ import annotations

import keras
import numpy as np
import pytest

from agents.deep.actor_critic import ActorCritic
from agents.deep.dqn import DQN

CLIP = 1e-3


def one_update_deltas(**hyperparameters) -> tuple[np.ndarray, np.ndarray]:
    """The actor's and the critic's weight changes over one update (2 envs x 5 steps of CartPole).

    RMSprop with epsilon 1 and a learning rate of 1 is plain gradient descent here: its step is
    g / sqrt(0.01 g^2 + 1), and a gradient clipped to a norm of 1e-3 makes that g to a part in 1e8.
    """
    agent = ActorCritic(
        "CartPole-v1",
        seed=5,
        n_envs=2,
        n_steps=5,
        max_grad_norm=CLIP,
        optimizer_epsilon=1.0,
        actor_learning_rate=1.0,
        critic_learning_rate=1.0,
        **hyperparameters,
    )
    before = [np.concatenate([w.ravel() for w in m.get_weights()]) for m in (agent.actor, agent.critic)]
    agent.learn(10)
    after = [np.concatenate([w.ravel() for w in m.get_weights()]) for m in (agent.actor, agent.critic)]
    return after[0] - before[0], after[1] - before[1]


def test_separate_clipping_gives_each_network_the_whole_norm():
    actor, critic = one_update_deltas()
    np.testing.assert_allclose([np.linalg.norm(actor), np.linalg.norm(critic)], [CLIP, CLIP], rtol=1e-4)


def test_joint_clipping_shares_one_norm_and_value_coef_weights_the_critic():
    separate_actor, separate_critic = one_update_deltas()
    actor, critic = one_update_deltas(clip_jointly=True)
    np.testing.assert_allclose(np.hypot(np.linalg.norm(actor), np.linalg.norm(critic)), CLIP, rtol=1e-4)
    assert np.linalg.norm(actor) < 0.5 * CLIP  # the critic's larger gradient takes most of the norm
    # The same gradients, only scaled: each network's step points where its separately clipped one did.
    for joint, alone in ((actor, separate_actor), (critic, separate_critic)):
        cosine = joint @ alone / (np.linalg.norm(joint) * np.linalg.norm(alone))
        assert cosine > 1 - 1e-4  # float32 differences of weights
    heavy_actor, heavy_critic = one_update_deltas(clip_jointly=True, value_coef=1.0)
    ratio = np.linalg.norm(critic) / np.linalg.norm(actor)
    np.testing.assert_allclose(
        np.linalg.norm(heavy_critic) / np.linalg.norm(heavy_actor), 2 * ratio, rtol=1e-4
    )


def test_optimizer_epsilon_reaches_both_optimisers_and_bad_values_are_refused():
    agent = ActorCritic("CartPole-v1", seed=0, optimizer_epsilon=1e-10, optimizer="rmsprop")
    assert agent.actor_optimizer.epsilon == agent.critic_optimizer.epsilon == 1e-10
    for name in ("optimizer_epsilon", "value_coef"):
        with pytest.raises(ValueError, match=name):
            ActorCritic("CartPole-v1", **{name: 0.0})


def assert_torch_init(model: keras.Model, fan_ins: list[int]) -> None:
    """Every Dense layer's kernel and bias uniform in +-1/sqrt(fan_in), PyTorch's default Linear init."""
    dense = [layer for layer in model.layers if isinstance(layer, keras.layers.Dense)]
    assert [layer.kernel.shape[0] for layer in dense] == fan_ins
    for layer in dense:
        bound = 1 / np.sqrt(layer.kernel.shape[0])
        for w in (layer.kernel.numpy(), layer.bias.numpy()):
            assert np.abs(w).max() <= bound and np.any(w)
            if w.size >= 64:  # uniform in +-bound, not squeezed inside it
                assert np.abs(w).max() > 0.8 * bound
        if layer.kernel.shape[1] == 64:  # uniform: a standard deviation of bound / sqrt(3)
            np.testing.assert_allclose(layer.kernel.numpy().std(), bound / np.sqrt(3), rtol=0.2)


def test_torch_init_draws_weights_and_biases_within_one_over_root_fan_in(tmp_path):
    agent = ActorCritic("Pendulum-v1", seed=0, ortho_init=False, hidden=(64, 64))
    for model in (agent.actor, agent.critic):
        assert_torch_init(model, [3, 64, 64])
    # a fresh initialiser per layer: two layers of one shape start apart
    assert not np.array_equal(
        agent.actor.get_layer("hidden_1").kernel, agent.critic.get_layer("hidden_1").kernel
    )
    orthogonal = ActorCritic("Pendulum-v1", seed=0)
    assert not np.any(orthogonal.actor.get_layer("hidden_0").bias.numpy())
    agent.learn(64)
    agent.save(tmp_path / "agent")
    plain = keras.saving.load_model(tmp_path / "agent" / "actor.keras")  # safe mode: built-in initialisers
    obs = np.random.default_rng(0).uniform(-1, 1, (8, 3)).astype(np.float32)
    np.testing.assert_allclose(plain.predict(obs, verbose=0), agent.actor.predict(obs, verbose=0), rtol=1e-6)


def test_dqn_torch_init_starts_as_sb3_dqn_and_its_save_loads_in_safe_mode(tmp_path):
    agent = DQN("MountainCar-v0", seed=0, torch_init=True, hidden=(64, 64), learning_starts=0)
    assert_torch_init(agent.q_network, [2, 64, 64])
    glorot = DQN("MountainCar-v0", seed=0, hidden=(64, 64))
    assert not np.any(glorot.q_network.get_layer("hidden_0").bias.numpy())
    agent.learn(64)
    agent.save(tmp_path / "agent")
    plain = keras.saving.load_model(tmp_path / "agent" / "q_network.keras")
    obs = np.random.default_rng(0).uniform(-1, 0.5, (8, 2)).astype(np.float32)
    np.testing.assert_allclose(plain.predict(obs, verbose=0), agent.q_values(obs), rtol=1e-6)


def test_dqn_torch_adam_steps_as_pytorch_and_loads_with_it(tmp_path):
    """torch_adam: the optimiser carries PyTorch's epsilon and placement (tests/test_optimizer.py checks the
    step against PyTorch's formula); a load keeps both, two loads train alike, and the step is not Keras'."""
    kw = dict(seed=2, torch_adam=True, hidden=(32, 32), learning_starts=100, buffer_size=2000, batch_size=32)
    agent = DQN("CartPole-v1", **kw)
    assert agent.optimizer.epsilon == 1e-8 and agent.optimizer.epsilon_inside_correction
    assert not hasattr(DQN("CartPole-v1", seed=2).optimizer, "epsilon_inside_correction")
    agent.learn(300).save(tmp_path / "half")
    first, second = DQN.load(tmp_path / "half"), DQN.load(tmp_path / "half")
    assert first.optimizer.epsilon_inside_correction and first.optimizer.epsilon == 1e-8
    first.learn(300)
    second.learn(300)
    for a, b in zip(first.q_network.weights, second.q_network.weights, strict=True):
        np.testing.assert_array_equal(a.numpy(), b.numpy())
    straight = DQN("CartPole-v1", **kw).learn(600)
    keras_adam = DQN("CartPole-v1", **{**kw, "torch_adam": False}).learn(600)
    assert not np.array_equal(keras_adam.q_network.weights[0].numpy(), straight.q_network.weights[0].numpy())

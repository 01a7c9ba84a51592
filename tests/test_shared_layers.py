"""A layer shared between an agent's networks (a common torso) is one layer again after a load.

Each `.keras` file holds its own copy of a shared layer; `model_files.save_models` records which layers are
shared and `load_models` ties the copies back, so a resumed run trains one torso, as the saved one did.
"""

from __future__ import annotations

import json

import keras
import numpy as np
import pytest

from agents import DDPG, ActorCritic, load_agent
from agents.deep import networks


class SharedTorsoAC(ActorCritic):
    """Actor and critic on one Dense torso."""

    def build_actor(self) -> keras.Model:
        inputs, x = self.observation_input()
        self.torso = keras.layers.Dense(16, activation="tanh", name="torso")
        logits = keras.layers.Dense(int(self.action_space.n), name="logits")(self.torso(x))
        return keras.Model(inputs, logits, name="actor")

    def build_critic(self) -> keras.Model:
        inputs, x = self.observation_input()
        value = keras.layers.Dense(1, name="value")(self.torso(x))
        return keras.Model(inputs, value, name="critic")


class SharedEncoderDDPG(DDPG):
    """The actor's observation encoder is also the critic's."""

    def build_actor(self) -> keras.Model:
        inputs, x = networks.observation_input(self.observation_space)
        self.encoder = keras.layers.Dense(16, activation="relu", name="encoder")
        unit = keras.layers.Dense(self.action_space.shape[0], activation="tanh", name="unit")(self.encoder(x))
        return keras.Model(inputs, networks.scaled_to_bounds(unit, self.action_space, "action", "actor"))

    def build_critic(self) -> keras.Model:
        obs, x = networks.observation_input(self.observation_space)
        action = keras.Input(shape=self.action_space.shape, name="action")
        both = keras.layers.Concatenate()([self.encoder(x), action])
        return keras.Model([obs, action], keras.layers.Dense(1, name="q")(both), name="critic")


def _weights(agent) -> list[np.ndarray]:
    return [w.numpy() for w in agent.actor.weights + agent.critic.weights]


def test_an_actor_critic_torso_is_one_layer_after_a_load_and_the_resume_is_exact(tmp_path) -> None:
    agent = SharedTorsoAC("CartPole-v1", seed=0, n_envs=2, n_steps=5)
    agent.learn(100)
    agent.save(tmp_path / "save")
    agent.runner.obs = None  # a loaded agent starts a new episode: the reference starts one too
    agent.learn(100)

    loaded = load_agent(tmp_path / "save")
    assert loaded.actor.get_layer("torso") is loaded.critic.get_layer("torso")
    loaded.learn(100)
    assert all(np.array_equal(a, b) for a, b in zip(_weights(agent), _weights(loaded), strict=True))
    saved = json.loads((tmp_path / "save" / "shared_layers.json").read_text())
    assert saved == {"shared": [{"actor": "torso", "critic": "torso"}]}


def test_a_ddpg_encoder_shared_with_its_critic_resumes_exactly(tmp_path) -> None:
    """Pendulum's episodes are 200 steps, so the save falls between two episodes."""
    kwargs = dict(seed=1, learning_starts=50, batch_size=32, buffer_size=1000, hidden=(16,))
    agent = SharedEncoderDDPG("Pendulum-v1", **kwargs)
    agent.learn(200)
    agent.save(tmp_path / "save")
    agent.learn(200)

    loaded = load_agent(tmp_path / "save")
    assert loaded.actor.get_layer("encoder") is loaded.critic.get_layer("encoder")
    loaded.learn(200)
    assert all(np.array_equal(a, b) for a, b in zip(_weights(agent), _weights(loaded), strict=True))


def test_a_save_without_sharing_writes_no_record_and_a_bad_record_is_refused(tmp_path) -> None:
    ActorCritic("CartPole-v1", seed=0, hidden=(8,)).save(tmp_path / "plain")
    assert not (tmp_path / "plain" / "shared_layers.json").exists()

    SharedTorsoAC("CartPole-v1", seed=0).save(tmp_path / "save")
    record = tmp_path / "save" / "shared_layers.json"
    record.write_text(json.dumps({"shared": [{"actor": "torso", "critic": "value"}]}))
    with pytest.raises(ValueError, match="shared_layers.json does not fit the saved models"):
        load_agent(tmp_path / "save")
    record.write_text(json.dumps({"shared": [{"actor": "torso", "critic": "no_such_layer"}]}))
    with pytest.raises(ValueError, match="shared_layers.json does not fit the saved models"):
        load_agent(tmp_path / "save")


def test_a_record_tying_weightless_layers_of_other_kinds_is_refused(tmp_path) -> None:
    """The actor's Rescaling and the critic's Concatenate hold no weights: equal weights prove nothing."""
    agent = SharedEncoderDDPG("Pendulum-v1", seed=0, hidden=(16,))
    agent.save(tmp_path / "save")
    concat = next(layer.name for layer in agent.critic.layers if isinstance(layer, keras.layers.Concatenate))
    rescale = next(layer.name for layer in agent.actor.layers if isinstance(layer, keras.layers.Rescaling))
    record = tmp_path / "save" / "shared_layers.json"
    record.write_text(json.dumps({"shared": [{"actor": rescale, "critic": concat}]}))
    with pytest.raises(ValueError, match="shared_layers.json does not fit the saved models.*not a copy"):
        load_agent(tmp_path / "save")


class NestedShareAC(ActorCritic):
    """The critic uses a layer that sits inside the actor's nested body model."""

    def build_actor(self) -> keras.Model:
        inputs, x = self.observation_input()
        self.torso = keras.layers.Dense(8, activation="tanh", name="torso")
        body_in = keras.Input((4,))
        body = keras.Model(body_in, self.torso(body_in), name="body")
        return keras.Model(inputs, keras.layers.Dense(2, name="logits")(body(x)), name="actor")

    def build_critic(self) -> keras.Model:
        inputs, x = self.observation_input()
        return keras.Model(inputs, keras.layers.Dense(1, name="value")(self.torso(x)), name="critic")


def test_sharing_from_inside_a_nested_model_is_saved_with_a_warning(tmp_path) -> None:
    with pytest.warns(UserWarning, match=r"shared between \['actor', 'critic'\] from inside a nested model"):
        NestedShareAC("CartPole-v1", seed=0).save(tmp_path / "save")
    assert load_agent(tmp_path / "save").num_timesteps == 0

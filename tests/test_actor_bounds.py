"""A DDPG/TD3 actor.keras gives the bounded action itself, also for a user's actor that is not bounded."""

from __future__ import annotations

import json

import gymnasium as gym
import keras
import numpy as np
import pytest

from agents import DDPG, TD3, ActorCritic, load_agent
from agents.deep import bounds, networks

KWARGS = dict(seed=2, learning_starts=50, batch_size=32, buffer_size=1000, hidden=(16,))


class LinearActorTD3(TD3):
    """An actor with a linear output: predict clips it to Pendulum's [-2, 2]."""

    def build_actor(self) -> keras.Model:
        inputs, x = networks.observation_input(self.observation_space)
        x = keras.layers.Dense(16, activation="relu")(x)
        return keras.Model(inputs, keras.layers.Dense(1, name="raw_action")(x), name="actor")


def test_an_unbounded_actor_is_saved_clipped_and_loaded_unclipped(tmp_path) -> None:
    agent = LinearActorTD3("Pendulum-v1", **KWARGS)
    big = np.full((16, 1), 5.0, np.float32)  # actions far outside [-2, 2]
    agent.actor.get_layer("raw_action").kernel.assign(big)
    agent.learn(200)
    agent.save(tmp_path / "save")
    agent.learn(200)

    obs = np.random.default_rng(0).uniform(-1, 1, (64, 3)).astype(np.float32)
    plain = keras.saving.load_model(tmp_path / "save" / "actor.keras", safe_mode=True)
    raw = np.asarray(plain(obs))
    assert raw.min() >= -2.0 and raw.max() <= 2.0 and np.abs(raw).max() == 2.0  # clipped, some at a bound

    loaded = load_agent(tmp_path / "save")
    assert json.loads((tmp_path / "save" / bounds.CLIP_FILE).read_text()) == {
        "layers": list(bounds.CLIP_LAYERS)
    }
    assert [layer.name for layer in loaded.actor.layers if layer.name in bounds.CLIP_LAYERS] == []
    assert loaded.predict(obs).shape == raw.shape and np.allclose(raw, loaded.predict(obs), atol=1e-5)
    loaded.learn(200)  # the unclipped actor trains on, as it did before the save: the resume is exact
    before, after = agent.actor.weights + agent.critic.weights, loaded.actor.weights + loaded.critic.weights
    assert all(np.array_equal(a.numpy(), b.numpy()) for a, b in zip(before, after, strict=True))


def test_the_preset_actor_is_bounded_by_construction_and_saved_as_it_is(tmp_path) -> None:
    agent = TD3("Pendulum-v1", **KWARGS)
    low, high = agent.action_space.low, agent.action_space.high
    assert bounds.is_bounded(agent.actor, low, high)
    assert not bounds.is_bounded(LinearActorTD3("Pendulum-v1", **KWARGS).actor, low, high)
    inputs = keras.Input((3,))
    unit = keras.layers.Dense(1, activation="tanh")(inputs)  # [-1, 1] is within [-2, 2]; times 3 it is not
    assert bounds.is_bounded(keras.Model(inputs, unit), low, high)
    assert not bounds.is_bounded(keras.Model(inputs, keras.layers.Rescaling(3.0)(unit)), low, high)
    agent.save(tmp_path / "save")
    plain = keras.saving.load_model(tmp_path / "save" / "actor.keras", safe_mode=True)
    assert [layer.name for layer in plain.layers] == [layer.name for layer in agent.actor.layers]


def test_what_a_bound_cannot_be_read_from_and_the_clip_is_exact_at_awkward_bounds() -> None:
    low, high = np.array([-2.0], np.float32), np.array([2.0], np.float32)
    inputs = keras.Input((3,))
    tanh = keras.layers.Dense(1, activation="tanh")(inputs)
    rescale = keras.layers.Rescaling(10.0)  # called twice: on the tanh branch, then on a linear output
    rescale(tanh)
    linear = keras.layers.Dense(1)(inputs)
    assert not bounds.is_bounded(keras.Model(inputs, rescale(linear)), low, high)
    half = keras.layers.Rescaling(2.0, dtype="mixed_bfloat16")(tanh)  # bfloat16 rounding may cross a bound
    assert not bounds.is_bounded(keras.Model(inputs, half), low, high)

    # bounds where fl32(high - low) + low rounds above high (an ulp), and a user layer named like the clip
    rng = np.random.default_rng(0)
    pairs = (np.sort(rng.uniform(-3, 3, 2)).astype(np.float32) for _ in range(2000))
    lo, hi = next((lo, hi) for lo, hi in pairs if np.float32(np.float32(hi - lo) + lo) > hi)
    low, high = np.array([lo, 0.0709], np.float32), np.array([hi, 2.7028], np.float32)
    taken = keras.layers.Dense(2, name="from_unit_box")(keras.layers.Dense(4)(inputs))
    model = keras.Model(inputs, taken)
    names = bounds.clip_names(model)
    assert names == ["to_unit_box", "clip_unit_box", "from_unit_box_1"]
    clipped = bounds.with_clip(model, low, high, names)
    out = np.asarray(clipped(np.random.default_rng(0).normal(0, 100, (256, 3)).astype(np.float32)))
    assert (out >= low).all() and (out <= high).all() and (out == low).any()
    assert bounds.without_clip(clipped, names, "a test").layers[-1] is model.layers[-1]


class StrictFloat64(gym.Env):
    """Float64 action bounds that float32 does not hold (-0.3 and 0.1 round outwards), and a step that counts
    the actions outside its space, as an env asserting `action_space.contains(action)` would refuse them."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float64)
    action_space = gym.spaces.Box(np.array([-0.3, 0.1]), np.array([0.1, 0.7]), dtype=np.float64)

    def __init__(self) -> None:
        self.outside = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        return np.zeros(2), {}

    def step(self, action):
        self.outside += not self.action_space.contains(action)
        self._t += 1
        return self.np_random.uniform(-1, 1, 2), -float(np.sum(action)), False, self._t >= 20, {}


@pytest.mark.parametrize("cls", [DDPG, TD3])
def test_actions_stay_inside_a_float64_space_whose_bounds_float32_rounds_outwards(cls):
    """Clipped to the float32 copies of the bounds, actions at a bound fell outside the env's space (-0.3 in
    float32 is below -0.3): most of a noisy run's actions did. SB3 clips to the space's own bounds."""
    env = StrictFloat64()
    agent = cls(env, **{**KWARGS, "seed": 0, "noise_std": 3.0})  # noise: mostly at a bound
    agent.learn(300)
    assert env.outside == 0
    actions = agent.predict(np.random.default_rng(0).uniform(-1, 1, (64, 2)))
    assert actions.dtype == np.float64 and all(env.action_space.contains(a) for a in actions)


class StrictInteger(StrictFloat64):
    """An integer Box of actions (units to order, say) in one state, its reward best at [1, 3]."""

    action_space = gym.spaces.Box(0, 4, (2,), np.int64)

    def step(self, action):
        _, _, terminated, truncated, info = super().step(action)
        return np.zeros(2), -float(np.abs(action - np.array([1, 3])).sum()), terminated, truncated, info


@pytest.mark.parametrize("cls", [DDPG, TD3])
def test_an_integer_box_gets_whole_actions_of_its_own_dtype_the_nearest_to_the_actors(cls):
    """The env of an integer Box got float32 actions (3.16, 7.22), none of them in its space."""
    env = StrictInteger()
    agent = cls(env, **{**KWARGS, "seed": 0})
    agent.learn(1000)
    assert env.outside == 0
    obs = np.random.default_rng(0).uniform(-1, 1, (64, 2))
    actions = agent.predict(obs)
    assert actions.dtype == np.int64 and all(env.action_space.contains(a) for a in actions)
    np.testing.assert_array_equal(actions, np.clip(np.rint(agent.acting_output(obs)), 0, 4))
    assert agent.predict(np.zeros(2)).tolist() == [1, 3]  # what it learned


def test_actor_critic_gives_an_integer_box_the_nearest_whole_action_too() -> None:
    """ActorCritic cast its Gaussian's actions to an integer Box's dtype, which truncates (2.9 went as 2),
    where DDPG and TD3 give the nearest: a mean on an action got the one below it half the time."""
    agent = ActorCritic(StrictInteger(), seed=0)
    mean = agent.actor.get_layer("mean")
    kernel, bias = mean.get_weights()
    mean.set_weights([kernel * 300.0, bias + 2.0])  # means over the whole range, not all near 0
    obs = np.random.default_rng(0).uniform(-1, 1, (64, 2))
    means = np.asarray(agent.actor(obs.astype(np.float32)))
    assert (means > 0.5).any() and (means < 3.5).any()
    actions = agent.predict(obs)
    assert actions.dtype == np.int64
    np.testing.assert_array_equal(actions, np.clip(np.rint(means), 0, 4))

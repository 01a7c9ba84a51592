"""The Agent API every agent shares, exercised on the tabular agents (fast, exact)."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import agents
from agents import (
    TD3,
    Agent,
    ExpectedSarsa,
    QLearning,
    Sarsa,
    TabularActorCritic,
    evaluate,
    load_agent,
    make_agent,
)
from agents.config import parse_value
from agents.tabular.td_control import TDConfig

MAZE = "RobotMaze-v0"


def test_learn_in_pieces_equals_learn_at_once() -> None:
    a = QLearning(MAZE, seed=3).learn(1234).learn(4321)
    b = QLearning(MAZE, seed=3).learn(1234 + 4321)
    assert a.num_timesteps == b.num_timesteps == 5555
    assert a.episode_returns == b.episode_returns
    np.testing.assert_array_equal(a.q_table, b.q_table)


@pytest.mark.parametrize("cls", [QLearning, Sarsa, TabularActorCritic])
def test_same_seed_same_results_other_seed_other_results(cls: type) -> None:
    a, b, c = cls(MAZE, seed=7).learn(3000), cls(MAZE, seed=7).learn(3000), cls(MAZE, seed=8).learn(3000)
    assert a.episode_returns == b.episode_returns
    assert a.episode_returns != c.episode_returns


def test_save_round_trip_gives_the_same_greedy_action_in_every_state(tmp_path) -> None:
    agent = make_agent("q-learning", MAZE, seed=0).learn(5000)
    agent.save(tmp_path / "save")
    loaded = load_agent(tmp_path / "save")
    assert type(loaded) is QLearning
    states = np.arange(agent.observation_space.n)
    np.testing.assert_array_equal(agent.predict(states), loaded.predict(states))
    assert loaded.num_timesteps == 5000
    assert loaded.episode_returns == agent.episode_returns
    assert loaded.hyperparameters == agent.hyperparameters
    with np.load(tmp_path / "save" / "tables.npz", allow_pickle=False) as tables:
        np.testing.assert_array_equal(tables["q_table"], agent.q_table)
    config = json.loads((tmp_path / "save" / "config.json").read_text())
    assert config["class"] == "QLearning" and config["num_timesteps"] == 5000
    assert config["observation_space"] == {
        "type": "Discrete",
        "n": int(agent.observation_space.n),
        "start": 0,
    }
    assert config["version"] == agents.__version__


def test_two_loads_of_one_save_train_alike(tmp_path) -> None:
    TabularActorCritic(MAZE, seed=1).learn(2500).save(tmp_path / "s")
    a = TabularActorCritic.load(tmp_path / "s").learn(3000)
    b = TabularActorCritic.load(tmp_path / "s").learn(3000)
    np.testing.assert_array_equal(a.preferences, b.preferences)
    assert a.episode_returns == b.episode_returns and a.num_timesteps == 5500


def test_resume_restores_schedules_and_streams(tmp_path) -> None:
    agent = QLearning(MAZE, seed=2, epsilon_decay_steps=10_000).learn(4000)
    agent.save(tmp_path / "s")
    loaded = QLearning.load(tmp_path / "s")
    assert loaded.epsilon == pytest.approx(agent.epsilon)
    assert loaded.rng.bit_generator.state == agent.rng.bit_generator.state


def test_callback_runs_after_each_episode_and_can_stop_training() -> None:
    seen: list[int] = []

    def callback(agent: Agent) -> bool:
        seen.append(len(agent.episode_returns))
        return len(agent.episode_returns) < 3

    agent = QLearning(MAZE, seed=0).learn(100_000, callback=callback)
    assert seen == [1, 2, 3]
    assert agent.num_timesteps == sum(agent.episode_lengths) < 100_000


def test_predict_one_or_a_batch() -> None:
    agent = QLearning(MAZE, seed=0).learn(2000)
    single = agent.predict(5)
    assert np.ndim(single) == 0
    batch = agent.predict(np.array([5, 6, 7]))
    assert batch.shape == (3,) and batch[0] == single
    assert agent.predict(5, deterministic=False) in range(4)
    with pytest.raises(ValueError, match="observation"):
        agent.predict(np.zeros((2, 2), dtype=np.int64))


def test_hyperparameters_have_defaults_filled_in_and_are_json() -> None:
    agent = QLearning(MAZE, learning_rate=0.3)
    hp = agent.hyperparameters
    assert hp == {**json.loads(json.dumps(hp))}
    assert hp["learning_rate"] == 0.3 and set(hp) == {
        "learning_rate",
        "learning_rate_decay",
        "learning_rate_decay_start",
        "gamma",
        "initial_value",
        "epsilon_start",
        "epsilon_end",
        "epsilon_decay_steps",
        "epsilon_decay_per_state",
        "replay_updates",
        "replay_stochastic_only",
        "replay_buffer_size",
        "replay_expected",
        "model_optimism",
    }


def test_bad_hyperparameters_are_refused_by_name() -> None:
    with pytest.raises(TypeError, match="learning_rat"):
        QLearning(MAZE, learning_rat=0.1)
    with pytest.raises(TypeError, match="epsilon_decay_steps"):
        QLearning(MAZE, epsilon_decay_steps="many")
    with pytest.raises(ValueError, match="gamma"):
        QLearning(MAZE, gamma=1.5)
    with pytest.raises(ValueError, match="credit"):
        TabularActorCritic(MAZE, credit="sometimes")
    with pytest.raises(ValueError, match="total_timesteps"):
        QLearning(MAZE).learn(0)


def test_parse_value_types_text_by_the_declared_type() -> None:
    assert parse_value(TDConfig, "QLearning", "epsilon_decay_steps", "20_000") == 20_000
    assert parse_value(TDConfig, "QLearning", "epsilon_decay_steps", "1e5") == 100_000  # as learn(1e5) takes
    assert parse_value(TDConfig, "QLearning", "gamma", "0.9") == 0.9
    with pytest.raises(ValueError, match="epsilon_decay_steps"):
        parse_value(TDConfig, "QLearning", "epsilon_decay_steps", "1.5")
    with pytest.raises(TypeError, match="unknown hyperparameter 'alpha'"):
        parse_value(TDConfig, "QLearning", "alpha", "0.1")


def test_a_network_size_reads_with_or_without_brackets() -> None:
    """`--set hidden=400,300` and the `[400,300]` that bench/tune.py's --grid takes (and its logs quote)."""
    for text in ("400,300", "[400, 300]", "(400,300)", "64"):
        expected = (64,) if text == "64" else (400, 300)
        assert parse_value(TD3.Config, "TD3", "hidden", text) == expected
    with pytest.raises(ValueError, match="hidden"):
        parse_value(TD3.Config, "TD3", "hidden", "[400;300]")


def test_spaces_an_agent_cannot_handle_are_refused_by_name() -> None:
    with pytest.raises(ValueError, match="Discrete observation space.*Box"):
        QLearning("CartPole-v1")


def test_unknown_agent_names_the_choices() -> None:
    with pytest.raises(ValueError, match="q-learning") as err:
        make_agent("q-learnin", MAZE)
    assert "did you mean 'q-learning'" in str(err.value)


def test_make_agent_applies_the_preset_then_overrides() -> None:
    preset = agents.preset("q-learning", MAZE)["hyperparameters"]
    agent = make_agent("q-learning", MAZE, gamma=0.9)
    assert agent.hyperparameters["gamma"] == 0.9
    assert agent.hyperparameters["learning_rate"] == preset["learning_rate"]


def test_a_save_whose_spaces_do_not_fit_the_env_is_refused(tmp_path) -> None:
    QLearning(MAZE, seed=0).learn(10).save(tmp_path / "s")
    small = gym.make(MAZE, desc=["S.G"])
    with pytest.raises(ValueError, match="observation space Discrete"):
        QLearning.load(tmp_path / "s", env=small)
    with pytest.raises(ValueError, match="holds a QLearning, not a Sarsa"):
        Sarsa.load(tmp_path / "s")
    with pytest.raises(ValueError, match="holds a QLearning, not an ExpectedSarsa"):  # was "a ExpectedSarsa"
        ExpectedSarsa.load(tmp_path / "s")
    ExpectedSarsa(MAZE, seed=906).learn(10).save(tmp_path / "e")
    with pytest.raises(ValueError, match="holds an ExpectedSarsa, not a QLearning"):
        QLearning.load(tmp_path / "e")


def test_load_remakes_the_env_of_the_save_with_its_map(tmp_path) -> None:
    desc = ["S..", ".M.", "..G"]
    QLearning(gym.make(MAZE, desc=desc), seed=0).learn(500).save(tmp_path / "s")
    loaded = load_agent(tmp_path / "s")
    assert loaded.env.unwrapped.desc == desc


class _NaNRewardEnv(gym.Env):
    """A one-state env whose third step pays NaN: a broken env must stop training, not poison the table."""

    observation_space = gym.spaces.Discrete(1)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return 0, {}

    def step(self, action):
        self.t += 1
        return 0, float("nan") if self.t == 3 else 1.0, False, False, {}


def test_a_non_finite_reward_stops_training_naming_the_step() -> None:
    agent = QLearning(_NaNRewardEnv(), seed=0)
    with pytest.raises(FloatingPointError, match="non-finite reward nan at step 2"):
        agent.learn(10)
    assert np.isfinite(agent.q_table).all()


def test_evaluate_refuses_an_env_of_other_spaces() -> None:
    agent = QLearning("RobotMaze-v0", seed=0)
    assert len(evaluate(agent, "RobotMaze-v0", n_episodes=2, seed=0)) == 2
    with pytest.raises(ValueError, match=r"QLearning's observation space Discrete\(392\) does not fit"):
        evaluate(agent, "FrozenLake-v1", n_episodes=2)
    with pytest.raises(ValueError, match=r"QLearning's observation space .* Discrete\(50\)"):  # a power
        evaluate(agent, gym.make("RobotMaze-v0", random_map=5, map_seed=1), n_episodes=2)
    td3 = TD3("Pendulum-v1", seed=0)
    assert len(evaluate(td3, gym.wrappers.ClipAction(gym.make("Pendulum-v1")), n_episodes=1)) == 1  # wider
    with pytest.raises(ValueError, match=r"TD3's action space Box\(-2.0, 2.0.* the env's Box\(-1.0, 1.0"):
        evaluate(td3, gym.wrappers.RescaleAction(gym.make("Pendulum-v1"), -1.0, 1.0), n_episodes=1)


def test_using_agent_env_between_learn_calls_starts_a_new_episode_as_a_load_does(tmp_path) -> None:
    """The user's steps on agent.env (an evaluation, a reset) end the episode in progress unrecorded."""
    disturbed = QLearning(MAZE, seed=4).learn(130)
    disturbed.save(tmp_path / "save")
    evaluate(disturbed, disturbed.env, n_episodes=1)  # steps and resets the env training was stepping
    disturbed.learn(300)
    loaded = QLearning.load(tmp_path / "save").learn(300)  # a load starts a new episode too
    assert disturbed.episode_returns == loaded.episode_returns
    assert disturbed.episode_lengths == loaded.episode_lengths
    np.testing.assert_array_equal(disturbed.q_table, loaded.q_table)
    calm = QLearning(MAZE, seed=4).learn(130).learn(300)  # untouched: the episode at step 130 goes on
    assert calm.episode_lengths != loaded.episode_lengths


class _Repeat(gym.Wrapper):
    """Two inner steps an agent's step: the time limit below counts twice the agent's own steps."""

    def step(self, action):
        obs, first, terminated, truncated, info = self.env.step(action)
        if terminated or truncated:
            return obs, first, terminated, truncated, info
        obs, second, terminated, truncated, info = self.env.step(action)
        return obs, first + second, terminated, truncated, info


def test_learn_in_pieces_equals_learn_at_once_above_a_wrapper_that_steps_twice() -> None:
    whole = Sarsa(_Repeat(gym.make(MAZE)), seed=5).learn(700)
    pieces = Sarsa(_Repeat(gym.make(MAZE)), seed=5)
    for _ in range(100):
        pieces.learn(7)
    assert whole.episode_returns == pieces.episode_returns and whole.episode_lengths == pieces.episode_lengths


def test_building_and_loading_a_deep_agent_leaves_the_users_global_streams_alone(tmp_path) -> None:
    """Keras' set_random_seed reseeds Python's `random` and numpy's global stream: a random search seeding
    `random` once drew the same learning rate for every trial after the first agent was built."""
    import random

    def draws() -> list[float]:
        return [random.random(), float(np.random.rand())]

    random.seed(123)
    np.random.seed(5)
    expected = draws() + draws()
    random.seed(123)
    np.random.seed(5)
    got = draws()
    agents.DQN("CartPole-v1", seed=0, learning_starts=10).learn(20).save(tmp_path / "dqn")
    agents.load_agent(tmp_path / "dqn")
    assert got + draws() == expected


def test_unseeded_deep_agents_start_from_other_weights() -> None:
    """seed=None is fresh randomness, as in SB3: a loop building unseeded agents to see run-to-run spread
    must not get one start over and over (Python's `random` is put back after each build)."""
    starts = [agents.DQN("CartPole-v1").q_network.weights[0].numpy() for _ in range(2)]
    starts += [agents.ActorCritic("CartPole-v1").actor.weights[0].numpy() for _ in range(2)]
    assert not np.array_equal(starts[0], starts[1]) and not np.array_equal(starts[2], starts[3])

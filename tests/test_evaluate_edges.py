"""`evaluate` with a seed repeats itself, and evaluating on the env training steps does not corrupt it."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from agents import DQN, ActorCritic, QLearning, evaluate


def test_a_seeded_stochastic_evaluation_repeats_and_leaves_the_agent_as_it_was():
    agent = ActorCritic("CartPole-v1", seed=0, n_envs=2, n_steps=5).learn(200)
    first = evaluate(agent, "CartPole-v1", 5, deterministic=False, seed=7)
    assert evaluate(agent, "CartPole-v1", 5, deterministic=False, seed=7) == first
    twin = ActorCritic("CartPole-v1", seed=0, n_envs=2, n_steps=5).learn(200)
    obs = np.zeros((50, 4), np.float32)
    np.testing.assert_array_equal(agent.predict(obs, False), twin.predict(obs, False))  # its own stream


def test_evaluating_on_the_training_env_starts_a_new_training_episode():
    """Without a time limit to tell by, the agent would step on from its old observation into the
    evaluation's last state: a transition that never happened."""
    env = gym.make("CartPole-v1", max_episode_steps=-1)
    agent = DQN(env, seed=0, learning_starts=1000).learn(10)
    evaluate(agent, env, 1, seed=0)
    with_eval = agent.learn(300)
    plain = DQN(env, seed=0, learning_starts=1000).learn(10)
    plain._obs = None  # what evaluate must do: the episode in progress is over
    plain.learn(300)
    assert with_eval.episode_returns == plain.episode_returns
    buffer, other = with_eval.replay_buffer, plain.replay_buffer
    for field in ("obs", "next_obs", "actions", "rewards", "terminated"):
        np.testing.assert_array_equal(
            getattr(buffer, field)[: len(buffer)], getattr(other, field)[: len(other)]
        )
    maze = QLearning("RobotMaze-v0", seed=0).learn(5)  # a tabular agent too
    evaluate(maze, maze.env, 1)
    assert maze._obs is None


class _SB3Signature:
    """A policy with Stable-Baselines3's predict(observation, state, episode_start, deterministic) that
    pushes right when greedy and left otherwise: passed positionally, True would land on `state`."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def predict(self, observation, state=None, episode_start=None, deterministic=False) -> tuple:
        return np.array(1 if deterministic else 0), state


def test_a_stable_baselines3_model_is_evaluated_greedily_on_its_action():
    """`evaluate(sb3_model, ...)` failed on SB3's (action, state) pair, and acted stochastically."""
    pushing_right = evaluate(_SB3Signature(), "CartPole-v1", 2, seed=0)
    env = gym.make("CartPole-v1")
    expected = []
    for i in range(2):
        env.reset(seed=i)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(1)
            total, done = total + float(reward), terminated or truncated
        expected.append(total)
    assert pushing_right == expected


def test_a_real_stable_baselines3_model_plays_its_greedy_action() -> None:
    sb3 = pytest.importorskip("stable_baselines3")  # installed with the bench extra, not in CI
    model = sb3.A2C("MlpPolicy", "CartPole-v1", seed=0, device="cpu")
    env, expected = gym.make("CartPole-v1"), []
    for i in range(2):
        obs, _ = env.reset(seed=i)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(model.predict(obs, deterministic=True)[0])
            total, done = total + float(reward), terminated or truncated
        expected.append(total)
    assert evaluate(model, "CartPole-v1", 2, seed=0) == expected


class _Policy:
    """A user's policy object: the env's spaces, which evaluate checks, and a predict of its own shape."""

    def __init__(self, env: gym.Env, predict: Callable[..., Any]) -> None:
        self.observation_space, self.action_space = env.observation_space, env.action_space
        self.predict = predict


def test_a_predict_is_called_as_it_can_be_and_what_it_returns_is_played() -> None:
    """A tuple that is an action of the space is played whole (it was cut to its first number); `**kwargs` and
    a positional second parameter both get `deterministic`; a recurrent state is refused, not dropped."""
    lander = gym.make("LunarLanderContinuous-v3")  # Box(2,) actions: (0.5, -0.5) is one
    as_tuple = evaluate(_Policy(lander, lambda obs, greedy: (0.5, -0.5)), lander, 1, seed=0)
    array = np.array([0.5, -0.5], np.float32)
    as_array = evaluate(_Policy(lander, lambda obs, greedy: array), lander, 1, seed=0)
    assert as_tuple == as_array
    seen: list[Any] = []
    forwarding = _Policy(lander, lambda obs, **kwargs: seen.append(kwargs) or (np.zeros(2, np.float32), None))
    evaluate(forwarding, lander, 1, seed=0)
    assert seen[0] == {"deterministic": True}
    recurrent = _Policy(lander, lambda obs, deterministic: (np.zeros(2, np.float32), np.zeros(4)))
    with pytest.raises(ValueError, match="recurrent state"):
        evaluate(recurrent, lander, 1, seed=0)


def test_an_env_with_no_time_limit_is_cut_with_one_warning() -> None:
    """CliffWalking-v1 has no time limit: an untrained greedy Q-learner walks up into the top-left corner
    and bumps the wall forever, -1 a step, so evaluate never returned (nor train.py's first evaluation)."""
    agent = QLearning("CliffWalking-v1", seed=900)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert evaluate(agent, "CliffWalking-v1", 1, max_episode_steps=25) == [-25.0]  # asked for: no word
    with pytest.warns(UserWarning, match="no time limit, and episodes are cut at 10000 steps") as caught:
        assert evaluate(agent, "CliffWalking-v1", 2, seed=900) == [-10_000.0, -10_000.0]
    assert len(caught) == 1  # once per call, not per episode
    maze = gym.make("RobotMaze-v0").unwrapped  # a registered limit, lost with its wrapper
    with pytest.warns(UserWarning, match="cut at 10000 steps"):
        assert evaluate(QLearning(maze, seed=900), maze, 1) == [-10_000.0]
    with pytest.raises(ValueError, match="max_episode_steps must be a positive integer"):
        evaluate(agent, "CliffWalking-v1", 1, max_episode_steps=0)


def test_an_env_with_a_time_limit_is_evaluated_as_before() -> None:
    agent = QLearning("RobotMaze-v0", seed=901).learn(3000)
    by_hand, env = [], gym.make("RobotMaze-v0")
    for i in range(3):
        obs, _ = env.reset(seed=950 + i)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(agent.predict(obs))
            total, done = total + float(reward), terminated or truncated
        by_hand.append(total)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert evaluate(agent, "RobotMaze-v0", 3, seed=950) == by_hand
        assert evaluate(agent, "RobotMaze-v0", 3, seed=950, max_episode_steps=10_000) == by_hand
        looping = QLearning("CliffWalking-v1", seed=902)
        assert evaluate(looping, gym.make("CliffWalking-v1", max_episode_steps=40), 1) == [-40.0]


def test_a_watched_episode_of_an_env_with_no_time_limit_is_cut() -> None:
    """train.py --render / --gif play one episode: on CliffWalking-v1 a looping greedy policy rendered (or
    filled a GIF's frames) forever."""
    from experiment.playback import PLAY_MAX_STEPS, play

    frames: list[str] = []
    env = gym.make("CliffWalking-v1", render_mode="ansi")
    with pytest.warns(
        UserWarning, match=f"no time limit: the episode shown was cut at {PLAY_MAX_STEPS} steps"
    ):
        assert play(QLearning(env, seed=900), env, 900, frames.append) == (-PLAY_MAX_STEPS, PLAY_MAX_STEPS)
    assert len(frames) == PLAY_MAX_STEPS + 1
    limited = gym.make("CliffWalking-v1", render_mode="ansi", max_episode_steps=30)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # its own limit ends it: no word
        assert play(QLearning(limited, seed=900), limited, 900, frames.append) == (-30.0, 30)

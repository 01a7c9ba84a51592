"""What an env gives the agents is checked where it arrives, each refusal naming it (agents/env_checks.py).

Found by a new user's envs: a Box of shape (0,) aborted the process inside oneDNN, an observation -1 from a
Discrete(3) env trained the table's last row, a reward of shape (1,) failed in float() with numpy's words, a
batch of one observation went into DQN's replay as it came, and uint8 images filled the replay as float32.
"""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from agents import DQN, TD3, ActorCritic, QLearning, load_agent, make_agent
from agents.replay import ReplayBuffer

ROOT = Path(__file__).resolve().parents[1]


class Odd(gym.Env):
    """Episodes of 4 steps whose observation, from `obs_at(t)`, and reward are whatever the test says."""

    def __init__(
        self, observation_space: gym.Space, obs_at: Any, reward: Any = 1.0, action_space=None
    ) -> None:
        self.observation_space, self.obs_at, self.reward = observation_space, obs_at, reward
        self.action_space = action_space or gym.spaces.Discrete(2)
        self.t = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        self.t = 0
        return self.obs_at(0), {}

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict]:
        self.t += 1
        return self.obs_at(self.t), self.reward, self.t == 4, False, {}


@pytest.mark.parametrize("cls", [DQN, ActorCritic, TD3])
def test_a_box_with_an_axis_of_size_0_is_refused_at_construction(cls: type) -> None:
    empty = gym.spaces.Box(-1.0, 1.0, (0,), np.float32)
    actions = gym.spaces.Box(-1.0, 1.0, (1,), np.float32) if cls is TD3 else None
    with pytest.raises(ValueError, match=r"needs a Box \(shape \(n,\) or more, n >= 1\) observation space"):
        cls(Odd(empty, lambda t: np.zeros(0, np.float32), action_space=actions))
    box = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    if cls is not DQN:
        with pytest.raises(ValueError, match="action space"):
            cls(Odd(box, lambda t: np.zeros(2, np.float32), action_space=empty))


@pytest.mark.parametrize(
    ("cls", "what"), [(QLearning, "observation"), (QLearning, "action"), (DQN, "action")]
)
def test_a_box_of_shape_nothing_where_no_box_is_taken_is_refused_naming_the_space_needed(
    cls: type, what: str
) -> None:
    # The refusal said "needs a Box (shape (n,) or more, n >= 1) ... space": a Box, to an agent taking none.
    scalar = gym.spaces.Box(-1.0, 1.0, (), np.float32)
    good = gym.spaces.Discrete(3) if cls is QLearning else gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    spaces = {"observation_space": good, "action_space": gym.spaces.Discrete(2), f"{what}_space": scalar}
    with pytest.raises(ValueError, match=rf"^{cls.__name__} needs a Discrete {what} space, got Box"):
        cls(Odd(spaces["observation_space"], lambda t: 0, action_space=spaces["action_space"]))


@pytest.mark.parametrize("cls", [QLearning, DQN])
def test_an_observation_outside_a_discrete_space_is_refused_naming_it(cls: type) -> None:
    agent = cls(Odd(gym.spaces.Discrete(3), lambda t: -1 if t == 2 else t % 3), seed=0)
    with pytest.raises(ValueError, match=r"observation -1 at step 1: not an index of Discrete\(3\)"):
        agent.learn(10)


def test_an_observation_of_another_shape_is_refused_naming_it() -> None:
    box = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    agent = DQN(Odd(box, lambda t: np.zeros((1, 4), np.float32)), seed=0)  # a batch of one, from reset
    with pytest.raises(ValueError, match=r"observation of shape \(1, 4\) at step 0"):
        agent.learn(10)


def test_a_reward_that_is_not_a_number_is_refused_naming_it() -> None:
    agent = QLearning(Odd(gym.spaces.Discrete(5), lambda t: t, reward=np.array([1.0])), seed=0)
    with pytest.raises(TypeError, match=r"reward that is not a number, array\(\[1.\]\), at step 0"):
        agent.learn(10)


def test_action_bounds_whose_range_float32_cannot_hold_are_refused() -> None:
    box = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    huge = gym.spaces.Box(np.finfo(np.float32).min, np.finfo(np.float32).max, (1,), np.float32)
    with pytest.raises(ValueError, match="a range float32 holds"):
        TD3(Odd(box, lambda t: np.zeros(2, np.float32), action_space=huge))


def test_integer_images_stay_integers_in_the_replay_and_are_learned_from_as_float32(tmp_path: Path) -> None:
    images = gym.spaces.Box(0, 255, (6, 6, 3), np.uint8)
    frames = np.random.default_rng(0).integers(0, 256, size=(5, 6, 6, 3), dtype=np.uint8)
    env = Odd(images, lambda t: frames[t])
    agent = DQN(env, seed=0, learning_starts=8, batch_size=4, buffer_size=64)
    agent.learn(16)
    buffer = agent.replay_buffer
    assert buffer.obs.dtype == np.uint8 and buffer.obs.nbytes == 64 * 6 * 6 * 3  # a quarter of float32's
    batch = buffer.gather(np.arange(4))
    assert batch.obs.dtype == np.float32 and np.array_equal(
        batch.obs, frames[[0, 1, 2, 3]].astype(np.float32)
    )
    agent.save(tmp_path / "a")
    assert np.array_equal(load_agent(tmp_path / "a", env=env).replay_buffer.obs, buffer.obs)
    # a save from before kept the images as float32: they load into the uint8 buffer unchanged
    older = {**buffer.state(), "obs": buffer.state()["obs"].astype(np.float32)}
    again = ReplayBuffer(64, (6, 6, 3), np.float32, (), np.int32, np.uint8)
    again.set_state(older)
    assert np.array_equal(again.obs, buffer.obs)


def test_train_py_reads_a_budget_written_as_sb3_users_write_it(tmp_path: Path) -> None:
    def train(steps: str) -> subprocess.CompletedProcess:
        args = ["--agent", "q-learning", "--env", "RobotMaze-v0", "--timesteps", steps, "--no-progress"]
        return subprocess.run([sys.executable, "train.py", *args, "--out", str(tmp_path / steps)], cwd=ROOT,
                              capture_output=True, text=True, timeout=120)  # fmt: skip

    assert train("2e3").returncode == 0
    refused = train("2.5")
    assert refused.returncode == 2 and "invalid integer value: '2.5'" in refused.stderr
    assert make_agent("q-learning", "RobotMaze-v0", seed=0).learn(2e3).num_timesteps == 2000


def test_a_load_without_env_says_the_saves_wrappers_are_not_rebuilt(tmp_path: Path) -> None:
    """Trained inside NormalizeReward, a save loaded by id alone came back on the bare env, without a word."""
    wrapped = gym.wrappers.NormalizeReward(gym.make("CartPole-v1"))
    make_agent("dqn", wrapped, seed=0, learning_starts=10).learn(20).save(tmp_path / "wrapped")
    with pytest.warns(UserWarning, match=r"inside wrappers \[.NormalizeReward.\].*pass env="):
        load_agent(tmp_path / "wrapped")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_agent(tmp_path / "wrapped", env=gym.wrappers.NormalizeReward(gym.make("CartPole-v1")))
        make_agent("dqn", "CartPole-v1", seed=0, learning_starts=10).learn(20).save(tmp_path / "bare")
        load_agent(tmp_path / "bare")


def test_actor_critic_refuses_a_non_finite_observation_at_the_end_of_a_short_learn() -> None:
    """Its rollout is checked when full; a learn() ending inside one returned as if all were well, and the
    run's NaN came out only at the next learn() (or never, for a short train.py run)."""
    box = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    env = Odd(box, lambda t: np.full(2, np.nan if t == 2 else 0.0, np.float32), action_space=box)
    with pytest.raises(FloatingPointError, match="non-finite observation from the env at step 1"):
        ActorCritic(env, seed=0, n_envs=1, n_steps=5).learn(4)


def test_actor_critic_refuses_an_observation_outside_a_discrete_space() -> None:
    env = Odd(gym.spaces.Discrete(3), lambda t: -1 if t == 2 else t % 3)
    with pytest.raises(ValueError, match=r"observation -1: not an index of Discrete\(3\)"):
        ActorCritic(env, seed=0, n_envs=2).learn(20)


def test_actor_critic_starts_new_episodes_after_an_env_raised() -> None:
    """A user who catches an env's error and learns on: one copy had stepped and the other had not, so an
    episode was recorded a step short (or long), where every episode is 4 steps."""

    class Flaky(Odd):
        calls = 0

        def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict]:
            Flaky.calls += 1
            if Flaky.calls == 12:  # the second copy, once the first has stepped
                raise RuntimeError("the simulator hiccuped")
            return super().step(action)

    box = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    agent = ActorCritic(Flaky(box, lambda t: np.full(2, t / 4, np.float32)), seed=0, n_envs=2, n_steps=3)
    with pytest.raises(RuntimeError, match="hiccuped"):
        agent.learn(40)
    agent.learn(40)
    assert agent.episode_lengths and set(agent.episode_lengths) == {4}


def test_after_a_refused_observation_training_goes_on_from_a_new_episode() -> None:
    """The check raised after env.step, before the agent moved on: a caught error and a second learn() went on
    from the stale observation, and an episode was recorded a step short, where every episode is 4."""
    bad = {"left": 1}

    def obs_at(t: int) -> int:
        if t == 2 and bad["left"]:
            bad["left"] -= 1
            return 7
        return t

    agent = QLearning(Odd(gym.spaces.Discrete(5), obs_at), seed=0)
    with pytest.raises(ValueError, match="observation 7"):
        agent.learn(50)
    agent.learn(50)
    assert set(agent.episode_lengths) == {4}
    first = {"reset": True}

    def index_at(t: int) -> int:  # -1 from the very first reset only
        if t == 0 and first.pop("reset", False):
            return -1
        return t % 3

    once = Odd(gym.spaces.Discrete(3), index_at)
    ac = ActorCritic(once, seed=0, n_envs=2)
    with pytest.raises(ValueError, match="observation -1"):
        ac.learn(8)  # the first reset's index is refused, and not acted on at the next learn()
    ac.learn(40)
    assert ac.episode_lengths and set(ac.episode_lengths) == {4}


def test_an_integer_box_whose_env_gives_floats_keeps_them() -> None:
    """A wrapper scaling pixels to [0, 1] that keeps the uint8 space: its values are not truncated to 0."""
    images = gym.spaces.Box(0, 255, (3,), np.uint8)
    agent = DQN(Odd(images, lambda t: np.array([0.0, 0.5, 0.9])), seed=0, learning_starts=100, buffer_size=64)
    agent.learn(12)
    assert agent.replay_buffer.obs.dtype == np.float32
    assert np.allclose(agent.replay_buffer.obs[:12], [0.0, 0.5, 0.9])

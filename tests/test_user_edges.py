"""The edges a new user runs into: each case here was found by trying the library as one (2026-12-24).

Episodes a stopping callback would have dropped, an env whose wrapper gymnasium cannot remake, a time limit
a save forgot, a damaged config.json, a model Keras could not load back, a save through a symlink, numbers
from numpy, observations outside the space, models that do not fit the agent, an actor without tanh,
and files a kill could leave half written.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import keras
import numpy as np
import pytest

import envs  # noqa: F401 - registers RobotMaze-v0
from agents import AGENTS, DDPG, DQN, TD3, ActorCritic, QLearning, agent_class, load_agent
from agents.registry import is_tabular

MAZE = "RobotMaze-v0"
ROOT = Path(__file__).resolve().parents[1]


def test_a_callback_that_stops_keeps_every_episode_its_step_finished() -> None:
    """Eight envs end their episodes together; stopping at the first must not lose the other seven."""

    def agent() -> ActorCritic:
        env = gym.make(MAZE, max_episode_steps=5)
        return ActorCritic(env, seed=0, n_envs=8, n_steps=5)

    whole = agent().learn(400)
    split = agent()
    split.learn(400, callback=lambda a: False)
    assert len(split.episode_returns) >= 8
    split.learn(400 - split.num_timesteps)
    assert split.episode_returns == whole.episode_returns
    assert split.episode_lengths == whole.episode_lengths


class HalfReward(gym.RewardWrapper):
    """A user's wrapper that does not record its constructor arguments, so gymnasium cannot remake it."""

    def reward(self, reward: float) -> float:
        return 0.5 * reward


def test_an_env_whose_wrapper_gymnasium_cannot_remake_is_copied_with_its_wrapper() -> None:
    agent = ActorCritic(HalfReward(gym.make("CartPole-v1")), seed=0, n_envs=2, n_steps=5)
    agent.learn(300)
    assert agent.episode_lengths
    np.testing.assert_allclose(agent.episode_returns, 0.5 * np.asarray(agent.episode_lengths))


def test_a_save_keeps_the_time_limit_given_to_make(tmp_path) -> None:
    agent = QLearning(gym.make(MAZE, max_episode_steps=20, slip=0.2), seed=0).learn(500)
    agent.save(tmp_path / "q")
    loaded = load_agent(tmp_path / "q")
    assert loaded.env.spec.max_episode_steps == 20
    assert loaded.env.spec.kwargs["slip"] == 0.2
    loaded.learn(2000)
    assert max(loaded.episode_lengths) == 20


@pytest.mark.parametrize(
    "field, value",
    [
        ("rng", None),
        ("rng", {"bit_generator": "PCG64", "state": 5}),
        ("num_timesteps", "abc"),
        ("seed", "x"),
        ("observation_space", {"type": "Box"}),
    ],
)
def test_a_damaged_config_json_is_refused_naming_the_field(tmp_path, field, value) -> None:
    QLearning(MAZE, seed=0).learn(100).save(tmp_path / "q")
    path = tmp_path / "q" / "config.json"
    config = json.loads(path.read_text())
    if value is None:
        del config[field]
    else:
        config[field] = value
    path.write_text(json.dumps(config))
    with pytest.raises(ValueError, match=f"config.json: {field} is not"):
        load_agent(tmp_path / "q")


def test_the_cli_answers_a_damaged_save_with_one_line_and_exit_2(tmp_path) -> None:
    QLearning(MAZE, seed=0).learn(100).save(tmp_path / "q")
    path = tmp_path / "q" / "config.json"
    config = json.loads(path.read_text())
    del config["rng"]
    path.write_text(json.dumps(config))
    cmd = [sys.executable, str(ROOT / "train.py"), "--no-progress", "--evaluate", str(tmp_path / "q")]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 2
    lines = [line for line in done.stderr.splitlines() if "rng" in line]
    assert len(lines) == 1 and "Traceback" not in done.stderr


class Unregistered(keras.layers.Layer):
    def call(self, x):
        return x * 1.0


class UnregisteredDQN(DQN):
    def build_q_network(self) -> keras.Model:
        inputs = keras.Input((4,))
        x = Unregistered()(keras.layers.Dense(8, activation="relu")(inputs))
        return keras.Model(inputs, keras.layers.Dense(2)(x))


def test_a_model_keras_could_not_load_back_is_refused_and_the_previous_save_kept(tmp_path) -> None:
    path = tmp_path / "dqn"
    DQN("CartPole-v1", seed=0, learning_starts=50).learn(100).save(path)
    before = {p.name: p.read_bytes() for p in path.iterdir()}
    agent = UnregisteredDQN("CartPole-v1", seed=1, learning_starts=50).learn(100)
    with pytest.raises(ValueError, match="Unregistered is not registered with Keras"):
        agent.save(path)
    assert {p.name: p.read_bytes() for p in path.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["dqn"]


def plain_swish(x):
    return x * keras.ops.sigmoid(x)


@keras.saving.register_keras_serializable(package="tests")
def registered_swish(x):
    return x * keras.ops.sigmoid(x)


def test_an_activation_keras_cannot_name_is_refused_when_the_agent_is_built(tmp_path) -> None:
    """Once it trained, saved a file no load could read (ActorCritic) or failed inside Keras (DQN's clone)."""

    def actor_with(activation) -> type[ActorCritic]:
        class Custom(ActorCritic):
            def build_actor(self) -> keras.Model:
                inputs = keras.Input((4,))
                hidden = keras.layers.Dense(8, activation=activation)(inputs)
                return keras.Model(inputs, keras.layers.Dense(2)(hidden))

        return Custom

    for activation, name in ((plain_swish, "plain_swish"), (lambda x: x, "<lambda>")):
        with pytest.raises(ValueError, match=f"the actor: layer .* has the activation {name}, which Keras"):
            actor_with(activation)("CartPole-v1", seed=0)

    class SwishDQN(DQN):
        def build_q_network(self) -> keras.Model:
            inputs = keras.Input((4,))
            return keras.Model(inputs, keras.layers.Dense(2, activation=plain_swish)(inputs))

    with pytest.raises(ValueError, match="the Q-network: layer .* plain_swish, which Keras cannot load back"):
        SwishDQN("CartPole-v1", seed=0)
    agent = actor_with(registered_swish)("CartPole-v1", seed=0).learn(100)  # registered: trains, saves, loads
    agent.save(tmp_path / "swish")
    again = type(agent).load(tmp_path / "swish")
    obs = np.zeros((3, 4), np.float32)
    np.testing.assert_array_equal(again.predict(obs), agent.predict(obs))


def test_weight_regularisers_are_added_to_the_loss_and_a_float64_output_is_refused() -> None:
    """Keras's fit adds a kernel_regularizer's penalty to the loss; the updates once ignored it."""

    def q_network(**options) -> type[DQN]:
        class Custom(DQN):
            def build_q_network(self) -> keras.Model:
                inputs = keras.Input((4,))
                hidden = keras.layers.Dense(16, activation="relu", **options)(inputs)
                return keras.Model(inputs, keras.layers.Dense(2, **options)(hidden))

        return Custom

    def kernel_norm(agent: DQN) -> float:
        return float(sum(np.sum(np.square(w)) for w in agent.q_network.get_weights()[::2]))

    plain, strong = (
        q_network(**options)("CartPole-v1", seed=0, learning_starts=50).learn(400)
        for options in ({}, {"kernel_regularizer": keras.regularizers.L2(1.0)})
    )
    assert kernel_norm(strong) < 0.8 * kernel_norm(plain)  # the penalty pulled the kernels in (9.3 -> 6.1)
    with pytest.raises(ValueError, match=r"the Q-network has an activity_regularizer"):
        q_network(activity_regularizer=keras.regularizers.L2(1.0))("CartPole-v1", seed=0)
    with pytest.raises(ValueError, match=r"the Q-network gives float64; end it with a float32 layer"):
        q_network(dtype="float64")("CartPole-v1", seed=0)


def test_saving_through_a_symlink_writes_into_the_folder_it_names(tmp_path) -> None:
    agent = QLearning(MAZE, seed=0).learn(100)
    agent.save(tmp_path / "real")
    (tmp_path / "link").symlink_to(tmp_path / "real")
    agent.learn(100).save(tmp_path / "link")
    assert (tmp_path / "link").is_symlink()
    assert load_agent(tmp_path / "real").num_timesteps == 200
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]


def test_numbers_from_numpy_are_taken_and_infinite_or_fractional_ones_refused() -> None:
    agent = DQN("CartPole-v1", seed=np.int64(0), batch_size=np.int64(16), gamma=np.float64(0.9))
    assert agent.config.batch_size == 16 and type(agent.config.batch_size) is int
    assert agent.learn(1e2).num_timesteps == 100  # learn(1e5), as SB3's users write it
    with pytest.raises(ValueError, match="learning_rate must be a finite number"):
        DQN("CartPole-v1", learning_rate=float("inf"))
    with pytest.raises(ValueError, match="total_timesteps must be a positive integer"):
        agent.learn(1.5)
    with pytest.raises(ValueError, match=r"seed must be an integer in \[0, inf\)"):
        QLearning(MAZE, seed=-1)
    with pytest.raises(ValueError, match=r"seed must be an integer in \[0, 4294967296\)"):  # Keras's limit
        DQN("CartPole-v1", seed=2**32)


def test_an_observation_outside_a_discrete_space_is_refused() -> None:
    agent = QLearning(MAZE, seed=0)
    n = agent.observation_space.n
    assert agent.predict(n - 1) in range(4)
    for outside in (-1, n, [0, n]):
        with pytest.raises(ValueError, match="is outside Discrete"):
            agent.predict(outside)


class InputlessActorCritic(ActorCritic):
    def build_actor(self) -> keras.Model:
        return keras.Sequential([keras.layers.Dense(16, activation="tanh"), keras.layers.Dense(2)])


def test_a_sequential_model_without_an_input_is_refused_naming_the_fix() -> None:
    with pytest.raises(ValueError, match=r"the actor has no defined inputs: .*keras\.Input"):
        InputlessActorCritic("CartPole-v1", seed=0)


def test_a_ddpg_save_whose_actor_file_is_a_critic_is_refused(tmp_path) -> None:
    DDPG("Pendulum-v1", seed=0, learning_starts=20, buffer_size=100).learn(30).save(tmp_path / "d")
    shutil.copy(tmp_path / "d" / "critic.keras", tmp_path / "d" / "actor.keras")
    with pytest.raises(ValueError, match="the actor takes 2 inputs"):
        load_agent(tmp_path / "d")


class LinearDDPG(DDPG):
    """A user's actor without the tanh: its raw output runs far past Pendulum's bounds of +-2."""

    def build_actor(self) -> keras.Model:
        obs = keras.Input(self.observation_space.shape)
        steep = keras.layers.Dense(1, kernel_initializer=keras.initializers.Constant(50.0))
        return keras.Model(obs, steep(obs))


def test_predict_keeps_an_unbounded_actor_within_the_action_bounds() -> None:
    agent = LinearDDPG("Pendulum-v1", seed=0, learning_starts=20, buffer_size=100)
    obs = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.01, 0.0, 0.0]], np.float32)
    raw = agent.actor(obs).numpy()
    assert raw.min() < -2 and raw.max() > 2  # the raw actor does leave the bounds
    np.testing.assert_allclose(agent.predict(obs), np.clip(raw, -2.0, 2.0), rtol=1e-6)
    assert agent.predict(obs[0]).shape == (1,)


def test_figures_and_json_files_are_replaced_by_a_rename_never_rewritten_in_place(tmp_path) -> None:
    """A reader holding the old file (or a kill mid-write) sees a whole file: the old inode is never
    opened for writing, and no temp file stays behind, even when the write itself fails."""
    from agents import saving
    from experiment.figures import learning_curve

    metrics = tmp_path / "metrics.csv"
    metrics.write_text("kind,step,return,mean,std\n" + "".join(f"train,{i},{i},,\n" for i in range(1, 30)))
    for path, write, starts in [
        (tmp_path / "curve.png", lambda p: learning_curve(metrics, p), b"\x89PNG\r\n\x1a\n"),
        (tmp_path / "summary.json", lambda p: saving.write_json(p, {"new": 1}), b'{\n  "new": 1\n}'),
    ]:
        path.write_text("old")
        keeper = tmp_path / f"keeper-{path.name}"
        keeper.hardlink_to(path)
        write(path)
        assert keeper.read_text() == "old" and path.stat().st_ino != keeper.stat().st_ino
        assert path.read_bytes().startswith(starts)
    (tmp_path / "taken" / "inside").mkdir(parents=True)  # a folder where the file should go: the rename fails
    with pytest.raises(IsADirectoryError):
        saving.write_json(tmp_path / "taken", {"new": 2})
    assert learning_curve(metrics, tmp_path / "bare") == tmp_path / "bare.png"  # as matplotlib names it
    kept = ["bare.png", "curve.png", "keeper-curve.png", "keeper-summary.json", "metrics.csv", "summary.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [*kept, "taken"]


@pytest.mark.parametrize("name", sorted(AGENTS))
def test_a_value_out_of_range_is_named_with_the_agent_the_user_made(name: str) -> None:
    """ "TD3: tau must be ...", not "TD3Config: ..." (nor, for a subclass, its parent's config)."""
    env = MAZE if is_tabular(name) else "Pendulum-v1" if name in ("ddpg", "td3") else "CartPole-v1"
    user_class = type(f"My{agent_class(name).__name__}", (agent_class(name),), {})
    for cls in (agent_class(name), user_class):
        with pytest.raises(ValueError, match=rf"^{cls.__name__}: gamma must be in \[0, 1\], got 2\.0$"):
            cls(env, seed=0, gamma=2)


def test_a_resume_refuses_before_training_when_a_save_folder_holds_a_users_file(tmp_path: Path) -> None:
    """The final save would fail only after the whole run's training; a file browser's .DS_Store is fine."""
    out = tmp_path / "run"

    def train(*args: str) -> subprocess.CompletedProcess:
        command = [sys.executable, str(ROOT / "train.py"), *args, "--no-progress"]
        return subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=tmp_path)

    first = train("--agent", "q-learning", "--env", MAZE, "--timesteps", "600", "--out", str(out))
    assert first.returncode == 0, first.stderr
    (out / "checkpoint" / ".DS_Store").write_bytes(b"\0")
    (out / "model" / "notes.txt").write_text("mine")
    proc = train("--resume", str(out), "--timesteps", "300")
    said = "model: it holds 'notes.txt', which a save would delete: move them out, or save to an empty or new"
    assert proc.returncode == 2 and proc.stderr.strip().splitlines()[-1].endswith(said + " folder")
    for save in ("model", "checkpoint"):  # nothing was trained: no checkpoint past the first run either
        assert json.loads((out / save / "config.json").read_text())["num_timesteps"] == 600
    assert "notes.txt" in {p.name for p in (out / "model").iterdir()}
    (out / "model" / "notes.txt").unlink()
    assert train("--resume", str(out), "--timesteps", "300").returncode == 0
    assert not (out / "checkpoint" / ".DS_Store").exists()  # replaced with the save


class DropoutTD3(TD3):
    def build_actor(self) -> keras.Model:
        obs = keras.Input(self.observation_space.shape)
        hidden = keras.layers.Dropout(0.2)(keras.layers.Dense(32, activation="relu")(obs))
        return keras.Model(obs, keras.layers.Rescaling(2.0)(keras.layers.Dense(1, activation="tanh")(hidden)))


def test_dropouts_draws_are_saved_so_loads_and_resumes_are_exact(tmp_path) -> None:
    """A .keras file keeps no seed-generator state: each load drew a new Dropout seed, and trained apart."""
    options = {"seed": 3, "learning_starts": 100, "hidden": [32, 32]}
    DropoutTD3("Pendulum-v1", **options).learn(200).save(tmp_path / "save")
    first, second = (DropoutTD3.load(tmp_path / "save").learn(150) for _ in range(2))
    whole = DropoutTD3("Pendulum-v1", **options).learn(350)
    for other in (second, whole):
        for mine, theirs in zip(first.actor.get_weights(), other.actor.get_weights(), strict=True):
            np.testing.assert_array_equal(mine, theirs)
    assert (tmp_path / "save" / "actor.seeds.npz").is_file()  # beside actor.keras: the generators' states

"""The harness pieces behind train.py's run folder: a Session's metrics.csv and the figures."""

from __future__ import annotations

import csv
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from PIL import Image

import envs
from agents import QLearning, TabularActorCritic
from experiment.figures import learning_curve, running_mean, seed_curves
from experiment.logs import COLUMNS
from experiment.maze_figures import _maze_states, policy_map, state_values
from experiment.playback import episode_gif
from experiment.training import Session


def test_running_mean_matches_the_definition() -> None:
    x = np.random.default_rng(0).normal(size=50)
    expected = [x[max(0, i - 9) : i + 1].mean() for i in range(50)]
    np.testing.assert_allclose(running_mean(x, 10), expected)


def test_seed_curves_run_to_the_longest_run_and_hold_a_stopped_runs_last_value() -> None:
    """A seed that solved at step 400 and stopped must not cut the figure of a seed that ran to 1,000."""
    quick = {"step": np.arange(100.0, 401.0, 100.0), "return": np.full(4, 500.0)}
    slow = {"step": np.arange(100.0, 1001.0, 100.0), "return": np.linspace(10.0, 100.0, 10)}
    marks, ys = seed_curves([quick, slow], n_marks=10)
    np.testing.assert_allclose(marks, np.arange(100.0, 1001.0, 100.0))
    np.testing.assert_allclose(ys[0], 500.0)
    np.testing.assert_allclose(ys[1], running_mean(slow["return"], 20))


def test_maze_states_follow_the_greedy_route_and_keep_all_powers_elsewhere() -> None:
    env = gym.make("RobotMaze-v0")
    maze = env.unwrapped
    agent = QLearning(env, seed=0)
    _, agent.q_table, _ = envs.solve(maze, gamma=0.99)  # the optimal route: RRRRRR DD L DD R DD
    cells, states = _maze_states(agent, maze)
    assert len(cells) == sum(ch not in "#GM" for row in maze.desc for ch in row)
    decoded = [maze.decode(int(s)) for s in states]
    assert [(r, c) for r, c, _ in decoded] == cells
    masks = {(r, c): m for r, c, m in decoded}
    assert maze.powers == [(0, 3), (2, 5), (4, 6)]  # bits 0, 1, 2
    assert masks[0, 0] == 0b111  # the start: every power present
    assert masks[0, 3] == masks[0, 4] == 0b110  # on the route, just after the first power
    assert masks[2, 5] == masks[3, 5] == masks[4, 5] == 0b100
    assert masks[4, 6] == masks[5, 6] == 0b000
    assert masks[6, 0] == masks[2, 2] == 0b111  # off the route: all powers still present


def test_state_values_read_what_each_agent_learns() -> None:
    env = gym.make("RobotMaze-v0")
    q = QLearning(env, seed=0)
    q.q_table = np.random.default_rng(1).normal(size=q.q_table.shape)
    states = np.arange(10)
    np.testing.assert_array_equal(state_values(q, states), q.q_table[:10].max(axis=1))
    ac = TabularActorCritic(env, seed=0)
    ac.values = np.random.default_rng(2).normal(size=ac.values.shape)
    np.testing.assert_array_equal(state_values(ac, states), ac.values[:10])


def test_policy_map_of_the_exact_solution(tmp_path: Path) -> None:
    env = gym.make("RobotMaze-v0")
    agent = QLearning(env, seed=0)
    _, agent.q_table, _ = envs.solve(env.unwrapped, gamma=0.99)
    policy_map(agent, env, tmp_path / "policy.png")
    with Image.open(tmp_path / "policy.png") as image:
        assert image.format == "PNG" and image.size[0] > 300


def test_session_rows_and_learning_curve(tmp_path: Path) -> None:
    agent = QLearning("FrozenLake-v1", seed=0)
    with Session(tmp_path, agent, tensorboard=False) as session:
        agent.learn(300, callback=session)
        session.log_eval(agent, [0.0, 1.0])
    with Session(tmp_path, agent, tensorboard=False) as session:  # a second session appends
        agent.learn(200, callback=session)
    with (tmp_path / "metrics.csv").open(newline="") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames) == COLUMNS
        rows = list(reader)
    train = [r for r in rows if r["kind"] == "train"]
    assert [float(r["return"]) for r in train] == agent.episode_returns
    assert [int(r["length"]) for r in train] == agent.episode_lengths
    assert next(r for r in rows if r["kind"] == "eval")["eval_mean"] == "0.5"
    learning_curve(tmp_path / "metrics.csv", tmp_path / "curve.png", threshold=0.7)
    with Image.open(tmp_path / "curve.png") as image:
        assert image.format == "PNG"


def test_session_drops_rows_past_the_agent_it_resumes(tmp_path: Path) -> None:
    agent = QLearning("FrozenLake-v1", seed=0)
    agent.learn(100)
    agent.save(tmp_path / "save")
    with Session(tmp_path, agent, tensorboard=False) as session:
        agent.learn(400, callback=session)
    older = QLearning.load(tmp_path / "save")
    Session(tmp_path, older, tensorboard=False).close()
    with (tmp_path / "metrics.csv").open(newline="") as f:
        assert all(int(r["step"]) <= 100 for r in csv.DictReader(f))


def test_episode_gif_needs_rgb_frames(tmp_path: Path) -> None:
    agent = QLearning("RobotMaze-v0", seed=0)
    with pytest.raises(ValueError, match="rgb_array"):
        episode_gif(agent, gym.make("RobotMaze-v0", render_mode="ansi"), tmp_path / "x.gif")


def event_steps(logdir: Path, tag: str) -> list[int]:
    """The steps of `tag` in every event file, read as TensorBoard reads them (TFRecords of Events)."""
    import tensorflow as tf
    from tensorflow.core.util import event_pb2

    steps = []
    for path in sorted(logdir.glob("events.out.tfevents.*")):
        for record in tf.data.TFRecordDataset(str(path)):
            event = event_pb2.Event.FromString(record.numpy())
            steps += [event.step for v in event.summary.value if v.tag == tag]
    return steps


def test_tensorboard_drops_the_steps_a_killed_run_wrote_past_the_save_it_resumes(tmp_path: Path) -> None:
    agent = QLearning("FrozenLake-v1", seed=0)
    with Session(tmp_path, agent) as session:
        agent.learn(100, callback=session)
        agent.save(tmp_path / "save")
        agent.learn(400, callback=session)  # then killed: these steps are lost
    lost = event_steps(tmp_path / "tensorboard", "episode/return")
    assert max(lost) > 150
    (events,) = (tmp_path / "tensorboard").iterdir()
    with events.open("ab") as f:
        f.write(b"\x40\x00\x00\x00\x00\x00\x00\x00torn")  # a record the kill cut short
    older = QLearning.load(tmp_path / "save")
    with Session(tmp_path, older) as session:
        older.learn(300, callback=session)
    steps = event_steps(tmp_path / "tensorboard", "episode/return")
    assert steps == sorted(set(steps)) and 300 < steps[-1] <= older.num_timesteps == 400
    assert [s for s in steps if s <= 100] == [s for s in lost if s <= 100]
    assert len(list((tmp_path / "tensorboard").iterdir())) == 2  # the two writers' files, no temp file


def test_policy_map_of_values_no_colour_bar_can_span(tmp_path: Path) -> None:
    """initial_value=1e308 trains and saves, then failed drawing policy.png ("arange: cannot compute length"),
    which train.py reported as bad input after the training had succeeded. Such cells are left blank."""
    agent = QLearning("RobotMaze-v0", seed=0, initial_value=1e308).learn(2_000)
    assert (state_values(agent, np.arange(392)) == 1e308).any()  # never-visited states keep it
    out = policy_map(agent, agent.env, tmp_path / "policy.png")
    assert Image.open(out).size[0] > 100

"""Saves are atomic and loads check before they trust (tabular agents here; deep agents in their tests)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from agents import QLearning, leftovers, load_agent, space_json

MAZE = "RobotMaze-v0"


def test_a_failed_save_leaves_the_previous_one_intact(tmp_path, monkeypatch) -> None:
    path = tmp_path / "s"
    agent = QLearning(MAZE, seed=0).learn(100)
    agent.save(path)
    before = {p.name: p.read_bytes() for p in path.iterdir()}

    def boom(folder) -> None:
        (folder / "tables.npz").write_bytes(b"half")
        raise OSError("disk full")

    monkeypatch.setattr(agent, "_save", boom)
    agent.learn(100)
    with pytest.raises(OSError, match="disk full"):
        agent.save(path)
    assert {p.name: p.read_bytes() for p in path.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["s"], "the temporary folder was not cleaned up"


def test_saving_again_replaces_the_save(tmp_path) -> None:
    agent = QLearning(MAZE, seed=0).learn(100)
    agent.save(tmp_path / "s")
    agent.learn(100)
    agent.save(tmp_path / "s")
    assert QLearning.load(tmp_path / "s").num_timesteps == 200
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s"]


def test_a_save_interrupted_between_renames_is_still_found(tmp_path) -> None:
    """Without renameat2 the old save is renamed aside first; a kill right then leaves it at .s.old."""
    QLearning(MAZE, seed=0).learn(100).save(tmp_path / "s")
    os.rename(tmp_path / "s", tmp_path / ".s.old")
    assert load_agent(tmp_path / "s").num_timesteps == 100


def test_saving_onto_a_file_is_refused(tmp_path) -> None:
    (tmp_path / "f").write_text("x")
    with pytest.raises(ValueError, match="not a directory"):
        QLearning(MAZE).save(tmp_path / "f")


def test_saving_under_a_file_is_refused_naming_it(tmp_path) -> None:
    """mkdir's own word was FileExistsError [Errno 17] naming only the file, not the save it stopped."""
    file = tmp_path / "some_file"
    file.write_text("x")
    agent = QLearning(MAZE, seed=900)
    with pytest.raises(ValueError, match=re.escape(f"save to {file}/x: its parent {file} is a file, not a")):
        agent.save(file / "x")
    with pytest.raises(ValueError, match=re.escape(f"save to {file}/x/y: {file} is a file, not a directory")):
        agent.save(file / "x" / "y")
    assert file.read_text() == "x" and list(tmp_path.iterdir()) == [file]


def test_a_save_replaces_only_the_files_of_the_save_it_finds(tmp_path) -> None:
    agent = QLearning(MAZE, seed=0).learn(50)
    agent.save(tmp_path / "s")
    agent.save(tmp_path / "s")  # a save over a save: replaced
    (tmp_path / "s" / "my_results.npz").write_bytes(b"mine")  # a user's file beside the save
    with pytest.raises(ValueError, match="holds 'my_results.npz', which a save would delete"):
        agent.save(tmp_path / "s")
    assert (tmp_path / "s" / "my_results.npz").read_bytes() == b"mine"
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "config.json").write_text('{"theme": "dark"}')  # not a save's config.json
    with pytest.raises(ValueError, match="holds no save"):
        agent.save(tmp_path / "notes")
    old = tmp_path / "old"  # a save from before config.json listed its files: its own files replaced
    agent.save(old)
    config = json.loads((old / "config.json").read_text())
    del config["files"]
    (old / "config.json").write_text(json.dumps(config))
    agent.save(old)
    assert json.loads((old / "config.json").read_text())["files"] == sorted(p.name for p in old.iterdir())


@pytest.fixture
def save(tmp_path):
    path = tmp_path / "s"
    QLearning(MAZE, seed=0).learn(300).save(path)
    return path


def test_missing_folder(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_agent(tmp_path / "nothing")


def test_folder_without_config(tmp_path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="config.json is missing"):
        load_agent(tmp_path / "empty")


def test_corrupt_config(save) -> None:
    (save / "config.json").write_text("{not json")
    with pytest.raises(ValueError, match="config.json is not valid JSON"):
        load_agent(save)


def test_unknown_class(save) -> None:
    config = json.loads((save / "config.json").read_text())
    (save / "config.json").write_text(json.dumps({**config, "class": "os.system"}))
    with pytest.raises(ValueError, match="'os.system', which is not built in"):
        load_agent(save)


def test_incompatible_format(save) -> None:
    config = json.loads((save / "config.json").read_text())
    (save / "config.json").write_text(json.dumps({**config, "format": 99, "version": "9.0.0"}))
    with pytest.raises(ValueError, match="format 99 by keras-actor-critic 9.0.0"):
        load_agent(save)


@pytest.mark.parametrize("damage", ["truncate", "garbage", "missing"])
def test_corrupt_tables(save, damage: str) -> None:
    tables = save / "tables.npz"
    if damage == "truncate":
        tables.write_bytes(tables.read_bytes()[:40])
    elif damage == "garbage":
        tables.write_bytes(os.urandom(2000))
    else:
        tables.unlink()
    with pytest.raises(ValueError, match="tables.npz"):
        load_agent(save)


def test_an_array_holding_objects_is_refused_not_unpickled(save) -> None:
    np.savez(save / "tables.npz", q_table=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ValueError, match="tables.npz"):
        load_agent(save)


def test_wrong_table_shape(save) -> None:
    np.savez(save / "tables.npz", q_table=np.zeros((3, 4)))
    with pytest.raises(ValueError, match="q_table has shape"):
        load_agent(save)


@pytest.mark.parametrize(
    ("edit", "says"),
    [
        ({"returns": lambda r: r[:, None]}, "returns is not one-dimensional"),
        ({"returns": lambda r: r.astype(str)}, "returns is not numbers"),
        ({"lengths": lambda n: n[:-1]}, "holds 3 returns and 2 lengths"),
        ({"lengths": lambda n: n + 0.5}, "lengths is not whole numbers"),
        ({"lengths": lambda n: -n}, "lengths is not whole numbers of 0 or more"),
    ],
)
def test_damaged_episodes_are_refused_naming_the_file(save, edit: dict, says: str) -> None:
    """An episodes.npz whose arrays do not make a history (edited, or from a buggy tool) was loaded as one
    (returns and lengths of different counts), or refused by numpy's words, naming no file."""
    with np.load(save / "episodes.npz") as saved:
        arrays = {k: saved[k][:3] for k in saved.files}  # three episodes
    np.savez(save / "episodes.npz", **{k: edit.get(k, lambda a: a)(a) for k, a in arrays.items()})
    with pytest.raises(ValueError, match=re.escape(f"{save / 'episodes.npz'}: {says}")):
        load_agent(save)


def test_spaces_round_trip_with_infinite_bounds() -> None:
    import gymnasium as gym

    space = gym.make("CartPole-v1").observation_space
    desc = json.loads(json.dumps(space_json.space_to_json(space), allow_nan=False))
    space_json.check_space_fits("observation", desc, space)
    bounds = r"Box\(\[-4.8, -inf, -0.418879, -inf\], \[4.8, inf, 0.418879, inf\], shape=\(4,\)\)"
    with pytest.raises(ValueError, match=bounds + r".*Discrete\(3\)"):
        space_json.check_space_fits("observation", desc, gym.spaces.Discrete(3))
    Box = gym.spaces.Box
    narrow, wide = (Box(-0.1, 0.1, (1,), dtype) for dtype in (np.float32, np.float64))
    space_json.check_space_fits("action", space_json.space_to_json(narrow), wide)  # float64 bounds: fit
    high = np.array([5.0, *[1.0] * 9], np.float32)
    other = high.copy()
    other[4] = 2.0  # both print as Box(0, [5, 1, ..., 1], shape=(10,)): the message names the bound
    with pytest.raises(ValueError, match=r"shape=\(10,\)\), whose high\[4\] is 2.0 where the save's is 1.0"):
        space_json.check_space_fits("observation", space_json.space_to_json(Box(0, high)), Box(0, other))


KILL_LOOP = textwrap.dedent(
    """
    import sys
    from agents import QLearning
    agent = QLearning("RobotMaze-v0", seed=0)
    print("ready", flush=True)
    while True:
        agent.learn(200)
        agent.save(sys.argv[1])
    """
)


@pytest.mark.slow
def test_sigkill_at_random_moments_never_leaves_a_broken_save(tmp_path) -> None:
    """Kill a train-and-save loop 12 times at random moments; every time the save loads."""
    path = tmp_path / "s"
    rng = np.random.default_rng(0)
    steps = []
    for _ in range(12):
        proc = subprocess.Popen(
            [sys.executable, "-c", KILL_LOOP, str(path)], stdout=subprocess.PIPE, text=True
        )
        assert proc.stdout.readline().strip() == "ready"
        deadline = time.monotonic() + 10
        while not (path / "config.json").exists() and time.monotonic() < deadline:
            time.sleep(0.005)
        time.sleep(float(rng.uniform(0.0, 0.3)))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        agent = load_agent(path)
        assert agent.num_timesteps % 200 == 0 and agent.num_timesteps > 0
        steps.append(agent.num_timesteps)
    assert len(set(steps)) > 1, "the kills all landed at the same point: the test saw nothing"


BIG_SAVE_LOOP = textwrap.dedent(
    """
    import sys
    import gymnasium as gym
    from agents import QLearning

    class Wide(gym.Env):  # 300,000 states: a 10 MB Q-table, a save long enough to be killed in
        observation_space, action_space = gym.spaces.Discrete(300_000), gym.spaces.Discrete(4)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return 0, {}

        def step(self, action):
            return 1, 0.0, True, False, {}

    agent = QLearning(Wide(), seed=0).learn(10)
    while True:
        agent.save(sys.argv[1])
    """
)


@pytest.mark.slow
def test_a_save_killed_mid_way_leaves_no_copy_behind_once_the_next_save_is_made(tmp_path: Path) -> None:
    """Each killed save left its temporary folder (a near-whole copy of the save) beside the target for
    good: a job killed again and again filled the disk with hidden copies of its checkpoint."""
    path = tmp_path / "s"
    proc = subprocess.Popen([sys.executable, "-c", BIG_SAVE_LOOP, str(path)])
    deadline = time.monotonic() + 60
    while not ((path / "config.json").is_file() and len(os.listdir(tmp_path)) > 1):  # the second save
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.001)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert len(os.listdir(tmp_path)) > 1, "the kill missed the save: the test saw nothing"
    assert json.loads((path / "config.json").read_text())["num_timesteps"] == 10  # the previous save
    QLearning(MAZE, seed=0).learn(50).save(path)
    assert os.listdir(tmp_path) == ["s"] and QLearning.load(path).num_timesteps == 50


def test_a_save_never_replaces_a_folder_that_is_not_a_save(tmp_path: Path) -> None:
    """The swap replaces the whole folder, so a user's files or a run folder's metrics would be deleted."""
    agent = QLearning("RobotMaze-v0", seed=0)
    agent.learn(50)
    mine = tmp_path / "mine"
    (mine / "sub").mkdir(parents=True)
    (mine / "notes.txt").write_text("keep me")
    with pytest.raises(ValueError, match=r"mine: it holds '(notes.txt|sub)', which a save would delete"):
        agent.save(mine)
    assert (mine / "notes.txt").read_text() == "keep me" and (mine / "sub").is_dir()
    run = tmp_path / "run"
    run.mkdir()
    (run / "run.json").write_text("{}")
    with pytest.raises(ValueError, match=r"holds no save \(config.json\).*a run folder's save is its model/"):
        agent.save(run)
    assert sorted(p.name for p in run.iterdir()) == ["run.json"]

    save = tmp_path / "save"
    save.mkdir()  # empty: fine
    agent.save(save)
    agent.learn(50)
    agent.save(save)  # a save: replaced
    assert QLearning.load(save).num_timesteps == 100
    (save / "README.txt").write_text("my notes on this save")
    with pytest.raises(ValueError, match="holds 'README.txt'"):
        agent.save(save)
    assert QLearning.load(save).num_timesteps == 100


def test_env_arguments_of_numpy_and_tuple_types_are_saved_and_others_refused_at_load(tmp_path: Path) -> None:
    import gymnasium as gym

    import envs  # noqa: F401  (registers RobotMaze-v0)

    for name, kwargs in {
        "numpy": {"random_map": 6, "map_seed": np.int64(7), "slip": np.float32(0.25)},
        "tuple": {"random_map": (4, 5), "map_seed": 3},
        "rows": {"desc": ("S.P", ".#.", "M.G")},  # a tuple of rows: once dropped, for the default map
    }.items():
        env = gym.make(MAZE, **kwargs)
        QLearning(env, seed=0).learn(10).save(tmp_path / name)
        again = load_agent(tmp_path / name).env.unwrapped
        assert again.desc == env.unwrapped.desc and again.slip == env.unwrapped.slip, name

    # map_name is not read when desc is given: an object, which JSON cannot hold
    env = gym.make("FrozenLake-v1", desc=["SF", "FG"], is_slippery=np.bool_(False), map_name=object())
    QLearning(env, seed=0).learn(10).save(tmp_path / "object")
    with pytest.raises(ValueError, match=r"arguments a save cannot keep \(map_name\): pass that env"):
        load_agent(tmp_path / "object")
    assert QLearning.load(tmp_path / "object", env=env).num_timesteps == 10
    # the same object from the env's registration: gym.make(id) gives it again, so the load needs no env
    kwargs = {"desc": ["SF", "FG"], "map_name": len}  # a function: gym.make's deep copy keeps it
    gym.register("ObjectKwarg-v0", entry_point=type(env.unwrapped), kwargs=kwargs, max_episode_steps=20)
    QLearning("ObjectKwarg-v0", seed=0).learn(10).save(tmp_path / "registered")
    assert load_agent(tmp_path / "registered").num_timesteps == 10


def test_a_copy_left_by_an_earlier_process_of_this_pid_is_removed(tmp_path: Path) -> None:
    """A job restarted after a kill often has the killed one's pid and host name (a container's restart: the
    same hostname, and the job pid 1 again): its copies were kept for good, their pid being alive (ours)."""
    path = tmp_path / "s"
    left = tmp_path / (leftovers.temp_folder(path).name[:-8] + "0123abcd")  # this host and pid, another save
    left.mkdir()
    (left / "tables.npz").write_bytes(b"half")
    QLearning(MAZE, seed=0).learn(50).save(path)
    assert os.listdir(tmp_path) == ["s"]

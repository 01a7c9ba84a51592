"""What a resume or an evaluation of a run folder takes from the folder, and what from the command line."""

from __future__ import annotations

import json

import pytest

import envs  # noqa: F401 - registers RobotMaze-v0
from experiment.inputs import UsageError
from experiment.playback import evaluate_save
from experiment.runs import RunSpec, resume_run, start_run

RANDOM_MAP = {"random_map": 4, "map_seed": 1003}


def _run(tmp_path, **env_kwargs):
    spec = RunSpec(
        "q-learning", "RobotMaze-v0", env_kwargs=env_kwargs, timesteps=300, eval_every=0, episodes=1
    )
    start_run(spec, tmp_path / "run", verbose=False)
    return tmp_path / "run"


@pytest.mark.parametrize("setting", ["episodes", "eval_episodes"])
def test_a_resume_with_zero_episodes_is_refused_before_it_trains(tmp_path, setting: str):
    run = _run(tmp_path)
    before = (run / "run.json").read_text(), (run / "model" / "config.json").read_text()
    with pytest.raises(UsageError, match="episodes must be a positive integer"):
        resume_run(run, 100, verbose=False, **{setting: 0})
    assert ((run / "run.json").read_text(), (run / "model" / "config.json").read_text()) == before
    assert resume_run(run, 100, verbose=False)["num_timesteps"] == 400  # the folder still resumes


def test_evaluating_with_one_env_argument_keeps_the_saved_map(tmp_path):
    run = _run(tmp_path, **RANDOM_MAP)  # a 4 x 4 map: the default map's agent would not fit its spaces
    saved = evaluate_save(run, episodes=2, verbose=False)
    slipless = evaluate_save(run, episodes=2, env_kwargs={"slip": 0.0}, verbose=False)
    assert slipless["exact"] == saved["exact"] and slipless["returns"] == saved["returns"]
    other = {"desc": ["S..P", ".#..", "....", "...G"]}  # a map of the user's (as many states) replaces it
    assert evaluate_save(run, episodes=2, env_kwargs=other, verbose=False)["exact"] != saved["exact"]
    assert json.loads((run / "model" / "config.json").read_text())["env_kwargs"] == RANDOM_MAP


def test_an_env_argument_spelled_as_in_python_is_that_value():
    from experiment.inputs import split_sets

    _, env_kwargs = split_sets(["env.is_slippery=False", "env.slip=None", "env.map=True", "env.name=x"])
    assert env_kwargs == {"is_slippery": False, "slip": None, "map": True, "name": "x"}


def test_a_reader_that_leaves_early_stops_train_py_quietly(tmp_path):
    """`train.py --evaluate DIR --render | head -1`: no "Broken pipe" error line, Unix's SIGPIPE status."""
    import subprocess
    import sys
    from pathlib import Path

    run = _run(tmp_path)
    train = Path(__file__).resolve().parents[1] / "train.py"
    args = [sys.executable, str(train), "--evaluate", str(run), "--render", "--episodes", "20"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader is gone before the first line: every write fails
    assert proc.wait(timeout=120) == 141
    assert proc.stderr.read() == b""

"""What a resume or an evaluation of a run folder takes from the folder, and what from the command line."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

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

    run = _run(tmp_path)
    train = Path(__file__).resolve().parents[1] / "train.py"
    args = [sys.executable, str(train), "--evaluate", str(run), "--render", "--episodes", "20"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader is gone before the first line: every write fails
    assert proc.wait(timeout=120) == 141
    assert proc.stderr.read() == b""


def test_a_live_sweeps_run_folders_are_its_own(tmp_path):
    """A user's resume of a live sweep's run, or a new run into a folder it has planned, is refused: the sweep
    would wipe it, or summarise a run it did not make. The sweep's own jobs go on."""
    from experiment import folder_lock
    from experiment.runs import run_job

    spec = RunSpec("q-learning", "RobotMaze-v0", timesteps=300, eval_every=0, episodes=1)
    out = tmp_path / "sweep"
    start_run(spec, out / "seed_0", verbose=False)
    (out / "sweep.json").write_text("{}")  # a sweep folder
    with folder_lock.holding(out):  # as the sweep's driver holds its OUT
        with pytest.raises(UsageError, match="is in use by a live run or sweep"):
            resume_run(out / "seed_0", 100, verbose=False)
        with pytest.raises(UsageError, match="is in use by a live run or sweep"):
            start_run(spec, out / "seed_1", verbose=False)
        assert not (out / "seed_1").exists()
        job = json.loads(json.dumps(spec.__dict__))
        assert run_job(job, str(out / "seed_2"))["num_timesteps"] == 300  # the sweep's own job
    assert resume_run(out / "seed_0", 100, verbose=False)["num_timesteps"] == 400  # the sweep is over
    with folder_lock.holding(tmp_path):  # a user's own `flock .lock train.py ...` in a folder not ours
        assert start_run(spec, tmp_path / "mine", verbose=False)["num_timesteps"] == 300


def test_a_sweep_planned_before_the_plan_had_a_version_resumes_as_it_ran(tmp_path):
    from experiment.sweep import resume_sweep, run_sweep

    options = {"timesteps": 200, "eval_every": 0, "episodes": 1, "workers": 1, "verbose": False}
    out = tmp_path / "old"
    run_sweep("q-learning", "RobotMaze-v0", seeds=[0], grid=["gamma=0.9,0.99"], out=out, **options)
    plan = json.loads((out / "sweep.json").read_text())
    del plan["version"], plan["map_files"]
    plan["grid"] = ["gamma=0.9,0.99,"]  # an empty item, which older plans dropped
    (out / "sweep.json").write_text(json.dumps(plan))
    assert len(resume_sweep(out, workers=1, verbose=False)["seeds"]) == 2
    plan["sets"] = [
        "epsilon_decay_steps=100"
    ]  # under a preset's epsilon_decay_per_state: meant max(100, ...)
    (out / "sweep.json").write_text(json.dumps(plan))
    with pytest.raises(UsageError, match="planned before 2026-12-25, and its epsilon_decay_steps means"):
        resume_sweep(out, workers=1, verbose=False)


def test_a_sweep_resumes_only_on_the_map_files_it_began_with(tmp_path, monkeypatch):
    from experiment.sweep import resume_sweep, run_sweep

    monkeypatch.chdir(tmp_path)
    (tmp_path / "my.map").write_text("S.G\n...\n")
    out = tmp_path / "sweep"
    options = {"timesteps": 200, "eval_every": 0, "episodes": 1, "workers": 1, "verbose": False}
    run_sweep(
        "q-learning", "RobotMaze-v0", seeds=[0, 1], grid=[], sets=["desc_file=my.map"], out=out, **options
    )
    assert resume_sweep(out, workers=1, verbose=False)["seeds"]  # the same file: resumes
    (tmp_path / "my.map").write_text("S...G\n.....\n")  # edited: finished runs were on the old map
    with pytest.raises(UsageError, match="the map file my.map is gone or has changed since this sweep began"):
        resume_sweep(out, workers=1, verbose=False)


def test_a_sweep_resume_names_the_flags_as_typed(tmp_path, capsys):
    from experiment.cli import main
    from experiment.sweep import run_sweep

    out = tmp_path / "sweep"
    run_sweep(
        "q-learning", "RobotMaze-v0", seeds=[0], grid=[], out=out, timesteps=100, workers=1, verbose=False
    )
    capsys.readouterr()
    assert main(["--resume", str(out), "--checkpoint-every", "5"]) == 2
    assert capsys.readouterr().err.startswith(
        "train.py: error: --checkpoint-every cannot be used with --resume"
    )


def _interrupted(args: list[str], training: Callable[[], bool], cwd: Path | None = None) -> str:
    """train.py with `args` (run in `cwd`), sent SIGINT once `training()` says it is under way: its exit
    status must be 130; the last line of its stderr."""
    import signal
    import subprocess
    import sys
    import time

    train = Path(__file__).resolve().parents[1] / "train.py"
    proc = subprocess.Popen([sys.executable, str(train), *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, cwd=cwd)  # fmt: skip
    deadline = time.monotonic() + 120  # a bound on the wait, not a timing
    while not training():
        if time.monotonic() > deadline:
            proc.kill()
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=120) == 130
    return proc.stderr.read().strip().splitlines()[-1]


def test_ctrl_c_keeps_a_checkpoint_and_says_how_to_go_on(tmp_path):
    """SIGINT mid-run: exit 130, checkpoint/ saved, and stderr's last line gives the resume command for the
    rest of the budget (steps done + steps left = the budget)."""
    import re

    budget, out = 20_000_000, tmp_path / "run"  # far more than the test waits for
    args = ["--agent", "q-learning", "--env", "RobotMaze-v0", "--out", str(out), "-n", str(budget)]
    args += ["--eval-every", "0", "--checkpoint-every", str(budget), "--no-progress"]
    metrics = out / "metrics.csv"
    last = _interrupted(args, lambda: metrics.exists() and metrics.stat().st_size >= 2000)
    found = re.search(rf"saved {re.escape(str(out))}/checkpoint; go on with: python train.py --resume (\S+) "
                      r"--timesteps (\d+)$", last)  # fmt: skip
    assert found and found[1] == str(out), last
    done = json.loads((out / "checkpoint" / "config.json").read_text())["num_timesteps"]
    assert 0 < done < budget and done + int(found[2]) == budget


def test_ctrl_c_of_a_sweep_says_how_to_go_on(tmp_path):
    """A sweep's driver stopped by SIGINT exited 130 without a word; it now names the resume of its folder,
    with the backend flags it was given (sweep.json keeps none: the bare resume of a `--backend ray` sweep
    ran the rest on this machine)."""
    out = tmp_path / "sweep"
    args = ["--agent", "q-learning", "--env", "RobotMaze-v0", "--seeds", "0-1", "-n", "20000000"]
    args += ["--eval-every", "0", "--workers", "1", "--retries", "0", "--out", str(out), "--no-progress"]
    last = _interrupted(args, lambda: bool(list(out.glob("*/metrics.csv"))))  # a run is training
    resume = f"python train.py --resume {out} --workers 1 --retries 0"
    assert last == f"interrupted: finished runs are kept; go on with: {resume}", last


def test_ctrl_c_of_a_sweep_without_out_names_the_folder_it_made(tmp_path):
    """Without --out the hint said "--resume OUT (the sweep's folder, named when it began)", a folder nothing
    had named: it now names the default folder the sweep is writing."""
    args = ["--agent", "q-learning", "--env", "RobotMaze-v0", "--seeds", "0-1", "-n", "20000000"]
    args += ["--eval-every", "0", "--workers", "1", "--no-progress"]
    last = _interrupted(args, lambda: bool(list(tmp_path.glob("runs/*/*/metrics.csv"))), cwd=tmp_path)
    [made] = (tmp_path / "runs").iterdir()
    assert made.name.startswith("RobotMaze-v0__q-learning__sweep__")
    resume = f"python train.py --resume runs/{made.name} --workers 1"
    assert last == f"interrupted: finished runs are kept; go on with: {resume}", last


def test_ctrl_c_after_training_says_the_save_is_whole(tmp_path):
    """SIGINT during the final evaluation (or the figures) exited 130 without a word: no learning_curve.png,
    and nothing said that model/ held the whole run. It now says so, and how to evaluate it."""
    import time

    out = tmp_path / "run"
    args = ["--agent", "q-learning", "--env", "RobotMaze-v0", "--out", str(out), "-n", "2000"]
    args += ["--eval-every", "0", "--episodes", "100000000", "--no-progress"]  # an endless final evaluation

    def evaluating() -> bool:
        if not (out / "model" / "config.json").is_file():
            return False
        time.sleep(0.5)  # past run.json's last write, into the evaluation
        return True

    last = _interrupted(args, evaluating)
    assert last == (
        f"interrupted after training: {out}/model holds all 2000 steps, but its final evaluation and "
        f"figures were not made; evaluate it with: python train.py --evaluate {out}"
    ), last
    assert not (out / "learning_curve.png").exists()

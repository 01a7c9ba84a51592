"""One driver per folder: a second train.py on a folder a live one is writing is refused, naming the
driver, and a killed driver leaves no lock behind. Real train.py processes, killed with SIGKILL."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # train.py in subprocesses

ROOT = Path(__file__).resolve().parents[1]
MAZE = ["--agent", "q-learning", "--env", "RobotMaze-v0"]
FOREVER = ["--timesteps", "1000000000", "--checkpoint-every", "1000000000", "--eval-every", "0"]


def train_py(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "train.py"), *args], capture_output=True, text=True, timeout=120
    )


def start_until(args: list[str], ready: Path | str) -> subprocess.Popen:
    """train.py in the background, returned once it trains: `ready` (a metrics.csv) holds a few episodes,
    or it printed the line starting with `ready` (a str)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, str(ROOT / "train.py"), *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    if isinstance(ready, str):
        if proc.stdout.readline().startswith(ready):
            return proc
    else:
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline:
            if ready.is_file() and ready.read_text().count("\n") > 3:
                return proc
            time.sleep(0.1)
    proc.kill()
    raise AssertionError(f"train.py ended or logged nothing: rc {proc.wait()}")


def in_use(folder: Path, pid: int) -> str:
    said = f"{folder} is in use by a live run or sweep (pid {pid})"
    return f"{said}: wait for it to end, or choose another --out"


def refused(done: subprocess.CompletedProcess, says: str) -> None:
    assert done.returncode == 2 and done.stdout == "", done.stderr
    assert done.stderr == f"train.py: error: {says}\n"


def test_a_live_run_is_in_use_and_once_killed_before_its_first_save_it_says_so(tmp_path: Path) -> None:
    """Not "not empty: --resume it" from a new run and "no save" from --resume: each says what it is."""
    out = tmp_path / "run"
    new_run, resume = [*MAZE, "--out", str(out)], ["--resume", str(out), "--timesteps", "10"]
    proc = start_until([*MAZE, *FOREVER, "--out", str(out)], out / "metrics.csv")
    try:
        inside = ["--resume", str(out / "model"), "--timesteps", "10"]  # a save inside the live run folder
        for args in (new_run, resume, inside):
            refused(train_py(*args), in_use(out, proc.pid))
    finally:
        proc.kill()
        proc.wait()
    assert json.loads((out / "run.json").read_text())["agent"] == "q-learning"
    assert not (out / "model").exists() and not (out / "checkpoint").exists()
    stopped = f"{out} holds a run stopped before its first save: nothing to resume; delete it"
    stopped += ", or choose a new --out"
    for args in (new_run, resume):  # SIGKILL left no lock: the folder is no longer in use
        refused(train_py(*args), stopped)


def test_resuming_a_sweep_its_live_driver_is_running_touches_none_of_its_runs(tmp_path: Path) -> None:
    """A second --resume would have cleared the running runs' folders as unfinished and run them again."""
    out = tmp_path / "sweep"
    proc = start_until([*MAZE, *FOREVER, "--seeds", "0-1", "--workers", "2", "--out", str(out)],
                       out / "seed_1" / "metrics.csv")  # fmt: skip
    try:
        before = {p: p.stat().st_ino for p in out.rglob("*") if p.is_file()}
        refused(train_py("--resume", str(out)), in_use(out, proc.pid))
        assert proc.poll() is None
        assert {p: p.stat().st_ino for p in before if p.exists()} == before
    finally:
        proc.kill()
        proc.wait()


def test_a_sweep_resume_leaves_a_run_folder_another_live_driver_holds(tmp_path: Path) -> None:
    """seed_0 of a killed sweep, resumed on its own and still training: resuming the sweep would clear
    it as unfinished under the live driver's feet."""
    out = tmp_path / "sweep"
    done = train_py(*MAZE, "--timesteps", "2000", "--seeds", "0-1", "--workers", "1", "--out", str(out))
    assert done.returncode == 0, done.stderr
    run = out / "seed_0"
    (run / "result.json").unlink()  # as a sweep killed before this run finished leaves it
    proc = start_until(["--resume", str(run), *FOREVER[:2]], "resuming")  # printed with the lock held
    try:
        refused(train_py("--resume", str(out)), in_use(run, proc.pid))
        assert proc.poll() is None and (run / "model" / "config.json").is_file()
    finally:
        proc.kill()
        proc.wait()

"""Sweeps that survive faults, as a person meets them on the command line: a worker killed by SIGKILL (as the
OOM killer would) costs only its own run, which is redone; a sweep killed half-way is finished by
`--resume OUT` with the results an undisturbed sweep gives. Real processes, real signals."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ray_cluster import descendants

pytestmark = pytest.mark.slow  # train.py in subprocesses

REPO = Path(__file__).resolve().parents[1]
SEEDS = "0-3"
SWEEP = ["--agent", "q-learning", "--env", "RobotMaze-v0", "--seeds", SEEDS, "--timesteps", "60000"]
SWEEP += ["--set", "epsilon_decay_steps=20000", "--json", "--no-progress"]


def start(*args: str) -> subprocess.Popen:
    cmd = [sys.executable, str(REPO / "train.py"), *args]
    return subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )


def finish(proc: subprocess.Popen) -> tuple[dict, str]:
    """The sweep's JSON summary (the last line of stdout) and its stderr."""
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-3000:]
    return json.loads(out.strip().splitlines()[-1]), err


def results(summary: dict) -> list[tuple]:
    """What must not depend on faults: per seed, whether it worked and what it learned."""
    return [(r["seed"], r["ok"], r["mean_return"], r["num_timesteps"]) for r in summary["seeds"]]


def wait_until(condition, proc: subprocess.Popen, what: str, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert proc.poll() is None, f"the sweep ended before {what}: {proc.stderr.read()[-2000:]}"
        assert time.monotonic() < deadline, f"no {what} in time"
        time.sleep(0.01)


@pytest.fixture(scope="module")
def undisturbed(tmp_path_factory: pytest.TempPathFactory) -> dict:
    return finish(start(*SWEEP, "--workers", "2", "--out", str(tmp_path_factory.mktemp("calm") / "OUT")))[0]


def test_a_killed_worker_costs_only_its_own_run(undisturbed: dict, tmp_path: Path) -> None:
    out = tmp_path / "OUT"
    proc = start(*SWEEP, "--workers", "2", "--out", str(out))
    running = lambda: all((out / f"seed_{s}" / "metrics.csv").is_file() for s in (0, 1))  # noqa: E731
    wait_until(running, proc, "two runs in progress")
    workers = [
        pid for pid in descendants(proc.pid) if "spawn_main" in Path(f"/proc/{pid}/cmdline").read_text()
    ]
    assert len(workers) == 2, workers
    os.kill(workers[0], signal.SIGKILL)
    summary, _ = finish(proc)
    assert results(summary) == results(undisturbed)
    assert sorted(r["attempts"] for r in summary["seeds"]) == [1, 1, 1, 2]
    assert summary["failed"] == 0 and all((out / f"seed_{s}" / "model").is_dir() for s in range(4))


def test_a_sweep_killed_half_way_is_finished_by_resume(undisturbed: dict, tmp_path: Path) -> None:
    out = tmp_path / "OUT"
    proc = start(*SWEEP, "--workers", "1", "--out", str(out))
    wait_until(lambda: (out / "seed_0" / "result.json").is_file(), proc, "a finished run")
    wait_until(lambda: (out / "seed_1" / "metrics.csv").is_file(), proc, "a second run in progress")
    os.killpg(proc.pid, signal.SIGKILL)  # the driver and its worker, mid-run
    proc.wait()
    assert not (out / "summary.json").exists()
    resumed = start("--resume", str(out), "--workers", "2", "--json", "--no-progress")
    summary, said = finish(resumed)
    assert results(summary) == results(undisturbed)
    assert [r["attempts"] for r in summary["seeds"]] == [1, 1, 1, 1]  # seed 0 kept with its one attempt
    assert f"1 of 4 runs already finished in {out}" in said


def test_resume_of_a_finished_sweep_runs_nothing_and_says_the_same(undisturbed: dict) -> None:
    again, _ = finish(start("--resume", undisturbed["out"], "--json", "--no-progress"))
    assert again == undisturbed  # every run kept, attempts and seconds included

"""Many seeds through train.py: the local pool gives each seed the single run's results; failures stay local.

Ray's side: tests/test_backends.py (a local Ray started in-process, the local pool's floats) and
tests/test_cluster.py (train.py on a real `ray start` cluster, the same per-seed results as locally)."""

from __future__ import annotations

import csv
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # train.py in subprocesses

ROOT = Path(__file__).resolve().parent.parent
TRAIN = str(ROOT / "train.py")
MAZE_RUN = ["--agent", "q-learning", "--env", "RobotMaze-v0", "--timesteps", "3000", "--episodes", "2"]
HAS_RAY = importlib.util.find_spec("ray") is not None


def train(*args: str, prelude: str = "") -> subprocess.CompletedProcess:
    run = f"runpy.run_path({TRAIN!r}, run_name='__main__')"
    code = f"{prelude}import runpy, sys; sys.argv = {[TRAIN, *args]!r}; {run}"
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)


def per_seed(out: Path) -> dict[int, tuple]:
    """What a run learned, seed by seed: its result, its episode returns and its Q-table."""
    summary = json.loads((out / "summary.json").read_text())
    found = {}
    for row in summary["seeds"]:
        folder = Path(row["out"])
        with (folder / "metrics.csv").open() as f:
            returns = [r["return"] for r in csv.DictReader(f) if r["kind"] == "train"]
        with np.load(folder / "model" / "tables.npz", allow_pickle=False) as tables:
            q = tables["q_table"].tobytes()
        found[row["seed"]] = (row["mean_return"], row["num_timesteps"], tuple(returns), q)
    return found


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path]:
    out = tmp_path_factory.mktemp("sweep") / "local"
    proc = train(*MAZE_RUN, "--seeds", "0-3", "--workers", "2", "--out", str(out), "--json")
    return proc, out


def test_local_sweep_writes_a_run_folder_per_seed_and_a_summary(local_sweep) -> None:
    proc, out = local_sweep
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert set(result) >= {"seeds", "aggregate", "out"}
    assert [r["seed"] for r in result["seeds"]] == [0, 1, 2, 3]
    assert all(r["ok"] and r["num_timesteps"] == 3000 for r in result["seeds"])
    assert set(result["aggregate"]) == {"n", "mean", "median", "iqm", "ci95_low", "ci95_high", "min", "max"}
    means = [r["mean_return"] for r in result["seeds"]]
    assert result["aggregate"]["mean"] == pytest.approx(np.mean(means))
    assert json.loads((out / "summary.json").read_text())["seeds"] == result["seeds"]
    assert (out / "learning_curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for seed in range(4):
        assert (out / f"seed_{seed}" / "model" / "config.json").is_file()


def test_a_sweep_run_equals_the_single_run_with_that_seed(local_sweep, tmp_path) -> None:
    _, out = local_sweep
    proc = train(*MAZE_RUN, "--seed", "2", "--out", str(tmp_path / "single"), "--json")
    assert proc.returncode == 0, proc.stderr
    with np.load(tmp_path / "single" / "model" / "tables.npz") as single:
        q_single = single["q_table"].tobytes()
    assert per_seed(out)[2][3] == q_single


def test_a_failing_run_is_reported_and_the_others_finish(tmp_path) -> None:
    out = tmp_path / "grid"
    proc = train(*MAZE_RUN, "--seeds", "0,1", "--grid", "env.slip=0.1,1.5", "--out", str(out), "--json")
    assert proc.returncode == 1, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    failed = [r for r in result["seeds"] if not r["ok"]]
    assert [(r["seed"], r["point"]) for r in failed] == [(0, {"env.slip": "1.5"}), (1, {"env.slip": "1.5"})]
    assert all("slip must be a probability" in r["error"] for r in failed)
    assert "FAILED" in proc.stderr and "seed 0 env.slip=1.5" in proc.stderr
    assert result["aggregate"]["env.slip=0.1"]["n"] == 2
    assert result["aggregate"]["env.slip=1.5"] is None
    assert (out / "env.slip=0.1" / "seed_1" / "metrics.csv").is_file()


@pytest.mark.parametrize(
    ("args", "prelude", "says"),
    [
        pytest.param(
            ["--backend", "ray", "--ray-address", "127.0.0.1:1"],
            "",
            "no Ray cluster answers at 127.0.0.1:1",
            marks=pytest.mark.skipif(not HAS_RAY, reason="Ray is not installed; CI installs it"),
        ),
        (
            ["--backend", "ray"],
            "sys_modules = __import__('sys').modules; sys_modules['ray'] = None; ",
            "pip install",
        ),
        (["--grid", "learning_rate=0.1,fast"], "", "learning_rate='fast' is not a valid float"),
    ],
)
def test_bad_sweeps_exit_2_with_one_line(tmp_path, args: list[str], prelude: str, says: str) -> None:
    proc = train(*MAZE_RUN, "--seeds", "0-1", *args, "--out", str(tmp_path / "x"), prelude=prelude)
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0], proc.stderr


def test_bad_seeds_exit_2() -> None:
    proc = train(*MAZE_RUN, "--seeds", "3-1")
    assert proc.returncode == 2 and "--seeds" in proc.stderr and "Traceback" not in proc.stderr

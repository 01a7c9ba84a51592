"""Many seeds through train.py: the local pool gives each seed the single run's results; failures stay local.

Ray's side: tests/test_backends.py (a local Ray started in-process, the local pool's floats) and
tests/test_cluster.py (train.py on a real `ray start` cluster, the same per-seed results as locally)."""

from __future__ import annotations

import csv
import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents import QLearning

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
    stats = {"n", "mean", "median", "iqm", "ci95_low", "ci95_high", "min", "max"}
    assert set(result["aggregate"]) == stats | {"optimal", "failed"}  # the maze has a model: checked exactly
    assert result["aggregate"]["failed"] == 0
    assert result["aggregate"]["optimal"] == sum(r["optimal"] for r in result["seeds"])
    assert all(r["optimal"] == (r["gap"] < 1e-6) for r in result["seeds"])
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
    """A grid point that diverges (DQN at learning rate 1e12: non-finite losses) fails in its runs only; bad
    values the plan can see are refused before any run (tests/test_sweep_stats.py)."""
    out = tmp_path / "grid"
    dqn = ["--agent", "dqn", "--env", "CartPole-v1", "--timesteps", "3000", "--episodes", "2"]
    proc = train(*dqn, "--seeds", "0,1", "--grid", "learning_rate=1e-3,1e12", "--out", str(out), "--json")
    assert proc.returncode == 1, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    failed = [r for r in result["seeds"] if not r["ok"]]
    assert [(r["seed"], r["point"]) for r in failed] == [
        (0, {"learning_rate": 1e12}),
        (1, {"learning_rate": 1e12}),
    ]
    assert all("non-finite" in r["error"] for r in failed)
    assert all(r["mean_return"] is None and "num_timesteps" in r for r in failed)  # every row has them
    assert "FAILED" in proc.stderr and "seed 0 learning_rate=1e12" in proc.stderr
    assert result["aggregate"]["learning_rate=1e-3"]["n"] == 2
    assert result["aggregate"]["learning_rate=1e12"] is None
    assert (out / "learning_rate=1e-3" / "seed_1" / "metrics.csv").is_file()


@pytest.fixture(scope="module")
def grid_sweep(tmp_path_factory) -> Path:
    """Two seeds times two learning rates, undisturbed."""
    out = tmp_path_factory.mktemp("grid") / "calm"
    grid = ["--seeds", "0-1", "--grid", "learning_rate=0.1,0.5"]
    proc = train(*MAZE_RUN, *grid, "--workers", "2", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    return out


def test_a_resumed_sweep_writes_the_summary_an_undisturbed_one_writes(grid_sweep: Path, tmp_path) -> None:
    """The runs kept keep the attempts they took; only the redone run's wall time may differ."""
    out = tmp_path / "resumed"
    shutil.copytree(grid_sweep, out)
    redone = out / "learning_rate=0.5" / "seed_1"
    (redone / "result.json").unlink()  # as a sweep killed before this run finished leaves it
    proc = train("--resume", str(out), "--workers", "1", "--json")
    assert proc.returncode == 0, proc.stderr
    assert f"3 of 4 runs already finished in {out}" in proc.stderr
    calm = json.loads((grid_sweep / "summary.json").read_text().replace(str(grid_sweep), str(out)))
    resumed = json.loads((out / "summary.json").read_text())
    assert [r["attempts"] for r in calm["seeds"]] == [1, 1, 1, 1]
    for summary in (calm, resumed):
        (row,) = [r for r in summary["seeds"] if r["out"] == str(redone)]
        assert row.pop("train_seconds") > 0
    assert resumed == calm


def test_grid_points_hold_the_values_the_runs_used(grid_sweep: Path) -> None:
    summary = json.loads((grid_sweep / "summary.json").read_text())
    assert [p["point"] for p in summary["points"]] == [{"learning_rate": 0.1}, {"learning_rate": 0.5}]
    assert [p["name"] for p in summary["points"]] == ["learning_rate=0.1", "learning_rate=0.5"]
    for row in summary["seeds"]:
        used = json.loads((Path(row["out"]) / "run.json").read_text())["hyperparameters"]
        assert row["point"] == {"learning_rate": used["learning_rate"]}
        assert isinstance(row["point"]["learning_rate"], float)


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


def test_out_naming_a_file_says_so_and_exits_2(tmp_path) -> None:
    """Not "already exists and is not empty, or --resume it": a file is no folder to resume."""
    notes = tmp_path / "notes.txt"
    notes.write_text("mine\n")
    for args in ([], ["--seeds", "0-1"]):  # a single run, then a sweep
        proc = train(*MAZE_RUN, *args, "--out", str(notes))
        assert proc.returncode == 2, (proc.stdout, proc.stderr)
        said = f"train.py: error: --out {notes} is a file, not a folder: choose a new folder for --out"
        assert proc.stderr.splitlines() == [said]
    assert notes.read_text() == "mine\n"


def test_out_inside_a_file_or_a_resumed_bare_save_into_a_full_folder_exits_2(tmp_path) -> None:
    notes = tmp_path / "notes.txt"
    notes.write_text("mine\n")
    proc = train(*MAZE_RUN, "--out", str(notes / "sub"))
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    said = f"--out {notes / 'sub'} is inside {notes}, which is a file: choose a new folder for --out"
    assert proc.stderr.splitlines() == [f"train.py: error: {said}"]
    QLearning("RobotMaze-v0", seed=0).learn(100).save(tmp_path / "bare")
    full = tmp_path / "full"
    full.mkdir()
    (full / "mine.txt").write_text("mine\n")
    proc = train("--resume", str(tmp_path / "bare"), "--timesteps", "100", "--out", str(full))
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert proc.stderr.splitlines() == [  # a folder of the user's own: no run to --resume in it
        f"train.py: error: {full} already exists and is not empty: choose a new --out"
    ]
    assert sorted(p.name for p in full.iterdir()) == ["mine.txt"]
    bare = tmp_path / "bare"
    proc = train(*MAZE_RUN, "--out", str(bare))  # a save: --resume is the way on
    assert proc.stderr.splitlines() == [
        f"train.py: error: {bare} already exists and is not empty: choose a new --out, or --resume {bare}"
    ]


def test_flags_a_mode_would_ignore_are_refused_with_one_line(tmp_path) -> None:
    """--evaluate, --resume and a single run refuse the flags they would not read, rather than ignore them."""
    run_dir = tmp_path / "run"
    assert train(*MAZE_RUN, "--out", str(run_dir)).returncode == 0
    cases = [
        (["--evaluate", str(run_dir), "--seeds", "0-2"], "--seeds does not apply to --evaluate"),
        (["--evaluate", str(run_dir), "--eval-every", "5"], "--eval-every does not apply to --evaluate"),
        (["--evaluate", str(run_dir), "--workers", "2"], "--workers does not apply to --evaluate"),
        (["--resume", str(run_dir), "--timesteps", "10", "--grid", "learning_rate=0.1,0.5"], "--grid cannot"),
        (["--resume", str(run_dir), "--timesteps", "10", "--backend", "local"], "--backend goes only with"),
        ([*MAZE_RUN, "--seeds", "0", "--ray-address", "127.0.0.1:1"], "--ray-address goes only with"),
    ]
    for args, said in cases:
        proc = train(*args)
        assert proc.returncode == 2, (args, proc.stdout, proc.stderr)
        assert len(proc.stderr.splitlines()) == 1 and said in proc.stderr, (args, proc.stderr)


def test_a_grid_over_map_files_gives_each_map_one_folder_under_out(tmp_path) -> None:
    """desc_file=a/m.map, desc_file=a%2Fm.map (a file so named) and a path too long for one file name: one
    folder each right under OUT, none nested, none shared. A sweep from before this layout still resumes."""
    from envs.maps import DEFAULT_MAP

    maps = [tmp_path / "a" / "m.map", tmp_path / "a%2Fm.map", tmp_path / ("d" * 120) / ("e" * 100) / "m.map"]
    for path, powers in zip(maps, ("P", ".", "P"), strict=True):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("\n".join(row.replace("P", powers) for row in DEFAULT_MAP) + "\n")
    out = tmp_path / "out"
    grid = ["--grid", "desc_file=" + ",".join(map(str, maps)), "--seeds", "0"]
    proc = train(*MAZE_RUN, *grid, "--workers", "2", "--out", str(out), "--json")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert [p["name"] for p in summary["points"]] == [f"desc_file={m}" for m in maps]
    folders = [Path(row["out"]) for row in summary["seeds"]]
    assert len(set(folders)) == 3 and all(f.parent.parent == out and f.name == "seed_0" for f in folders)
    assert folders[1].parent.name.endswith("a%252Fm.map") and len(folders[2].parent.name) < 220
    assert all((f / "model" / "config.json").is_file() for f in folders)

    legacy = out / f"desc_file={maps[0]}" / "seed_0"  # as the sweep before this layout nested it
    legacy.parent.mkdir(parents=True)
    folders[0].rename(legacy)
    folders[0].parent.rmdir()
    proc = train("--resume", str(out), "--json")
    assert proc.returncode == 0 and f"3 of 3 runs already finished in {out}" in proc.stderr, proc.stderr
    first = json.loads((out / "summary.json").read_text())["seeds"][0]
    assert Path(first["out"]) == legacy and first["mean_return"] == summary["seeds"][0]["mean_return"]


def test_a_new_sweep_into_a_sweeps_folder_is_offered_its_resume(local_sweep) -> None:
    _, out = local_sweep
    proc = train(*MAZE_RUN, "--seeds", "0-1", "--out", str(out))
    assert proc.returncode == 2 and proc.stderr.splitlines() == [
        f"train.py: error: {out} already exists and is not empty: choose a new --out, or --resume {out}"
    ], proc.stderr

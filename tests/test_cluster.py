"""A sweep on a real `ray start` cluster (tests/ray_cluster.py): token auth, a worker node that can see
neither the project nor the driver's OUT, results equal to the local backend's, folders back under OUT,
a killed worker redone, a wrong token refused in one line, and every process stopped by its pid."""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import pytest
import ray_cluster
from backend_jobs import OPTIMUM, comparable, maze_job, same_tables

from experiment.backends import run_many
from experiment.jobs import is_finished

pytest.importorskip("ray")
PROBLEM = ray_cluster.unshare_problem()
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(PROBLEM is not None, reason=f"no hidden worker node: {PROBLEM}"),
]
SEEDS = [0, 1, 2, 3]


@pytest.fixture(scope="module")
def cluster():
    base = Path(tempfile.mkdtemp(prefix="kac-ray-"))  # short: Ray's socket paths must fit in 107 bytes
    try:
        started = ray_cluster.start(base)  # stops what it started if it fails
    except BaseException:
        shutil.rmtree(base, ignore_errors=True)
        raise
    try:
        yield started
    finally:
        left = started.stop()
        shutil.rmtree(base, ignore_errors=True)
        assert left == [], f"processes of the test cluster still alive: {left}"


def test_a_sweep_on_a_cluster_ships_the_code_and_brings_the_folders_back(cluster, tmp_path):
    assert "worker node sees: /work [] /tmp [node]" in cluster.log("worker")  # nothing of ours there
    local = run_many(
        [maze_job(s, tmp_path / "local" / f"seed_{s}", timesteps=60_000) for s in SEEDS], workers=2
    )
    out = tmp_path / "OUT"
    jobs = [asdict(maze_job(s, out / f"seed_{s}", timesteps=60_000)) for s in SEEDS]

    driver = ray_cluster.drive(cluster, jobs)
    killed = None
    deadline = time.monotonic() + 120
    while killed is None and driver.poll() is None and time.monotonic() < deadline:
        busy = ray_cluster.runner_pids(cluster.processes["worker"].pid)
        if busy:  # a worker on the hidden node, mid-run: killed as the OOM killer would
            killed = busy[0]
            os.kill(killed, signal.SIGKILL)
        time.sleep(0.01)
    stdout, stderr = driver.communicate(timeout=240)

    assert driver.returncode == 0, stderr[-3000:]
    assert killed is not None
    results = json.loads(stdout.splitlines()[-1])
    assert all(r["ok"] for r in results), results
    assert sorted(r["attempts"] for r in results) == [1, 1, 1, 2]
    assert [comparable(r) for r in results] == [comparable(r) for r in local]  # the same floats
    assert [r["mean_return"] for r in results] == [OPTIMUM] * len(SEEDS)
    for s, result in zip(SEEDS, results, strict=True):
        assert result["out"] == str(out / f"seed_{s}")
        assert is_finished(out / f"seed_{s}")
        assert same_tables(out / f"seed_{s}", tmp_path / "local" / f"seed_{s}")
    assert sorted(p.name for p in out.iterdir()) == [f"seed_{s}" for s in SEEDS]  # no staging left


def test_a_token_the_cluster_does_not_know_is_refused_in_one_line(cluster, tmp_path):
    wrong = tmp_path / "wrong-token"
    wrong.write_text("0" * 64)
    code = (
        "import sys\n"
        "from experiment.backends import Job, run_many\n"
        "from experiment.ray_backend import ClusterError\n"
        "try:\n"
        "    run_many([Job('experiment.jobs:train_job', {})], backend='ray', ray_address=sys.argv[1])\n"
        "except ClusterError as e:\n"
        "    print(e, file=sys.stderr)\n"
        "    sys.exit(2)\n"
    )
    import subprocess

    done = subprocess.run(
        [sys.executable, "-c", code, cluster.address],
        env=cluster.driver_env(RAY_AUTH_TOKEN_PATH=str(wrong)),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2, done.stderr[-2000:]
    [line] = (
        done.stderr.strip().splitlines()
    )  # Ray's C++ client said it on fd 2 too, in a log line of its own
    assert line.startswith(f"the Ray cluster at {cluster.address} refused our token")
    assert "ray get-auth-token" in line


def test_ray_address_is_the_cluster_and_a_ray_start_here_is_not_joined_unasked(cluster, tmp_path):
    """Without --ray-address, ray.init took RAY_ADDRESS, or the last `ray start` cluster of this machine,
    unchecked, and with --workers failed on Ray's "num_cpus and num_gpus must not be provided". RAY_ADDRESS
    now names the cluster, checked as --ray-address is (a wrong token: one line); otherwise a new Ray
    starts here, whatever `ray start` left running."""
    import subprocess

    code = (
        "import json, sys\n"
        "from experiment.backends import Job, run_many\n"
        "from experiment.ray_backend import ClusterError\n"
        "try:\n"
        "    print(json.dumps(run_many([Job(**json.loads(sys.argv[1]))], backend='ray', workers=1)))\n"
        "except ClusterError as e:\n"
        "    sys.exit(f'refused: {e}')\n"
    )

    def drive(out: Path, **env: str) -> subprocess.CompletedProcess:
        job = json.dumps(asdict(maze_job(0, out, timesteps=2_000)))
        return subprocess.run([sys.executable, "-c", code, job], env=cluster.driver_env(**env),
                              capture_output=True, text=True, timeout=240)  # fmt: skip

    done = drive(tmp_path / "named", RAY_ADDRESS=cluster.address)
    assert done.returncode == 0, done.stderr[-3000:]
    assert json.loads(done.stdout.splitlines()[-1])[0]["ok"] and is_finished(tmp_path / "named")
    wrong = tmp_path / "wrong-token"
    wrong.write_text("0" * 64)
    done = drive(tmp_path / "refused", RAY_ADDRESS=cluster.address, RAY_AUTH_TOKEN_PATH=str(wrong))
    assert done.stderr.strip().splitlines()[-1].startswith(f"refused: the Ray cluster at {cluster.address}")
    here = Path(tempfile.mkdtemp(prefix="kac-t-"))  # short: Ray's socket paths must fit in 107 bytes
    try:  # RAY_TMPDIR/ray/ray_current_cluster: where `ray start` records the cluster that ray.init joins
        (here / "ray").mkdir()
        shutil.copy(cluster.base / "head" / "ray_current_cluster", here / "ray")
        done = drive(tmp_path / "here", RAY_TMPDIR=str(here))
        assert done.returncode == 0, done.stderr[-3000:]
        assert json.loads(done.stdout.splitlines()[-1])[0]["ok"] and is_finished(tmp_path / "here")
    finally:
        shutil.rmtree(here, ignore_errors=True)


def test_train_py_sweeps_on_the_cluster_as_it_does_locally(cluster, tmp_path):
    """The command a person types: the same per-seed results as the local pool, whole run folders under OUT
    (saves, metrics, TensorBoard, figures) though the worker node could see neither the code nor OUT."""
    import subprocess

    sweep = [
        sys.executable,
        str(ray_cluster.ROOT / "train.py"),
        "--agent",
        "q-learning",
        "--env",
        "RobotMaze-v0",
    ]
    sweep += ["--seeds", "0-3", "--timesteps", "20000", "--json", "--no-progress"]

    def run(*extra: str) -> dict:
        done = subprocess.run(
            [*sweep, *extra],
            env=cluster.driver_env(),
            capture_output=True,
            text=True,
            timeout=300,
            cwd=tmp_path,
        )
        assert done.returncode == 0, done.stderr[-3000:]
        return json.loads(done.stdout.strip().splitlines()[-1])

    local = run("--out", str(tmp_path / "local"), "--workers", "2")
    out = tmp_path / "OUT"
    remote = run("--out", str(out), "--backend", "ray", "--ray-address", cluster.address)
    keys = ("seed", "ok", "mean_return", "std_return", "num_timesteps")
    assert [{k: r[k] for k in keys} for r in remote["seeds"]] == [
        {k: r[k] for k in keys} for r in local["seeds"]
    ]
    assert remote["backend"] == "ray" and remote["failed"] == 0
    for s in range(4):
        folder = out / f"seed_{s}"
        assert is_finished(folder)
        assert {"model", "metrics.csv", "tensorboard", "learning_curve.png", "policy.png", "run.json"} <= {
            p.name for p in folder.iterdir()
        }
    assert (out / "summary.json").is_file() and (out / "learning_curves.png").is_file()


def test_a_sweep_that_loses_every_worker_node_stops_with_the_reason(tmp_path):
    """The only worker node dies mid-sweep: Ray would restart its actors where a CPU is free, and there is
    none, so the driver waited forever. It now stops after RESTART_WAIT, exit 2, one line."""
    import subprocess

    base = Path(tempfile.mkdtemp(prefix="kac-ray-"))
    lost = ray_cluster.start(base)
    driver = None
    try:
        out = tmp_path / "OUT"
        sweep = [sys.executable, str(ray_cluster.ROOT / "train.py"), "--agent", "q-learning"]
        sweep += ["--env", "RobotMaze-v0", "--seeds", "0-5", "--timesteps", "30000", "--set", "env.slip=0.2"]
        sweep += ["--backend", "ray", "--ray-address", lost.address, "--out", str(out), "--no-progress"]
        env = lost.driver_env(KAC_RAY_RESTART_WAIT="20")
        driver = subprocess.Popen(sweep, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 240
        while (
            not list(out.glob("seed_*/result.json")) and driver.poll() is None and time.monotonic() < deadline
        ):
            time.sleep(0.3)
        assert driver.poll() is None, "the sweep ended before the node was lost"
        os.killpg(lost.processes["worker"].pid, signal.SIGKILL)  # the machine is gone
        _, err = driver.communicate(timeout=240)
        errors = [line for line in err.splitlines() if line.startswith("train.py: error")]
        assert driver.returncode == 2, err[-2000:]
        assert errors == [
            "train.py: error: every Ray worker of this sweep is gone and none came back within 20 s: "
            "add a node, then --resume the sweep"
        ]
    finally:
        if driver is not None and driver.poll() is None:
            driver.kill()
        left = lost.stop()
        shutil.rmtree(base, ignore_errors=True)
        assert left == [], f"processes of the test cluster still alive: {left}"

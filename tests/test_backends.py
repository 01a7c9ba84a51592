"""experiment/backends.py and experiment/jobs.py with real worker processes: a SIGKILLed worker costs only
its own run, a job that raises is not retried, Ray gives the same floats, finished folders are told apart."""

from __future__ import annotations

import json
import os
import signal
import socket
import threading
import time
from pathlib import Path

import pytest
from backend_jobs import OPTIMUM, PARTIAL, comparable, maze_job, same_tables
from ray_cluster import descendants, listening_addresses, runner_pids

from experiment.backends import Job, run_many
from experiment.jobs import clear_unfinished, is_finished, read_result, write_result

SEEDS = [0, 1, 2, 3]


def kill_when_held(hold: Path, killed: list[int]) -> threading.Thread:
    """SIGKILL the worker that announces itself in `hold`, as the OOM killer would, once it is one of ours."""

    def watch() -> None:
        deadline = time.monotonic() + 60
        while not hold.exists() and time.monotonic() < deadline:
            time.sleep(0.02)
        pid = int(hold.read_text())
        assert pid in descendants(os.getpid()), "only a worker of this test's pool is killed"
        os.kill(pid, signal.SIGKILL)
        killed.append(pid)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


def test_a_killed_worker_costs_only_its_own_run_which_is_redone_alike(tmp_path):
    calm = run_many([maze_job(s, tmp_path / "calm" / f"seed_{s}") for s in SEEDS], workers=2)
    jobs = [maze_job(s, tmp_path / "kill" / f"seed_{s}") for s in SEEDS]
    hold = tmp_path / "held.pid"
    jobs[1] = Job("backend_jobs:held_train_job", {**jobs[1].kwargs, "hold": str(hold)}, out=jobs[1].out)
    killed: list[int] = []
    watcher = kill_when_held(hold, killed)
    finished: list[int] = []

    results = run_many(jobs, workers=2, on_done=lambda i, r: finished.append(i))

    watcher.join(1)
    assert len(killed) == 1
    assert all(r["ok"] for r in results), results
    assert [r["attempts"] for r in results] == [1, 2, 1, 1]
    assert sorted(finished) == [0, 1, 2, 3]
    assert [comparable(r) for r in results] == [comparable(r) for r in calm]
    assert [r["mean_return"] for r in results] == [OPTIMUM] * len(SEEDS)  # q-learning solved the maze
    assert not (tmp_path / "kill" / "seed_1" / PARTIAL).exists()  # the redo started from an empty folder
    for s, result in zip(SEEDS, results, strict=True):
        assert result["out"] == str(tmp_path / "kill" / f"seed_{s}")
        assert same_tables(tmp_path / "kill" / f"seed_{s}", tmp_path / "calm" / f"seed_{s}")
        assert read_result(result["out"]) == {
            k: v for k, v in result.items() if k not in ("ok", "attempts", "out")
        }


def test_a_job_that_raises_fails_alone_and_is_not_retried(tmp_path):
    jobs = [
        maze_job(0, tmp_path / "good"),
        maze_job(1, tmp_path / "bad", hyperparameters={"learning_rat": 0.1}),
    ]
    good, bad = run_many(jobs, workers=2)
    assert good["ok"] and good["attempts"] == 1 and good["mean_return"] == OPTIMUM
    assert not bad["ok"] and bad["attempts"] == 1
    assert (
        bad["error"].startswith("TypeError") and "'learning_rat'" in bad["error"] and "\n" not in bad["error"]
    )
    assert is_finished(tmp_path / "good") and not is_finished(tmp_path / "bad")


def test_a_worker_that_dies_every_time_is_given_up_after_the_retries(tmp_path):
    jobs = [Job("backend_jobs:segfault", {}, out=str(tmp_path / "crash")), maze_job(0, tmp_path / "fine")]
    crash, fine = run_many(jobs, workers=1, retries=1)
    assert not crash["ok"] and crash["attempts"] == 2
    assert "worker died (killed by SIGSEGV)" in crash["error"]
    assert fine["ok"] and fine["attempts"] == 1  # the pool replaced the dead worker and went on


def test_bad_arguments_are_refused_before_any_worker_starts():
    job = maze_job(0, Path("unused"))
    for kwargs, word in [
        ({"backend": "dask"}, "unknown backend 'dask'"),
        ({"workers": 0}, "workers must be a positive integer"),
        ({"retries": -1}, "retries must be an integer >= 0"),
    ]:
        with pytest.raises(ValueError, match=word):
            run_many([job], **kwargs)
    with pytest.raises(ValueError, match="use 'module:function'"):
        run_many([Job("experiment.jobs.train_job", {})])
    assert run_many([]) == []


# ---- finished or partial (what a sweep's --resume asks) ---------------------------------------------------


def test_a_folder_is_finished_only_once_its_result_is_written(tmp_path):
    folder = tmp_path / "run"
    assert not is_finished(folder) and read_result(folder) is None
    (folder / "model").mkdir(parents=True)
    (folder / ".result.json.0123.tmp").write_text('{"half": ')  # a write cut short never has the real name
    assert not is_finished(folder)
    (folder / "result.json").write_text('{"mean_return": 9')  # nor does a torn one count
    assert not is_finished(folder)
    assert clear_unfinished(folder) and not folder.exists()
    folder.mkdir()
    write_result(folder, {"mean_return": 93.0})
    assert read_result(folder) == {"mean_return": 93.0}
    assert not clear_unfinished(folder) and is_finished(folder)
    assert [p.name for p in folder.iterdir()] == ["result.json"]


# ---- Ray ------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_ray_in_process_gives_the_local_floats_and_redoes_a_killed_actors_run(tmp_path):
    pytest.importorskip("ray")
    jobs = [maze_job(s, tmp_path / "ray" / f"seed_{s}", timesteps=60_000) for s in SEEDS]
    local = run_many(
        [maze_job(s, tmp_path / "local" / f"seed_{s}", timesteps=60_000) for s in SEEDS], workers=2
    )
    killed: list[int] = []
    listening: set[str] = set()

    def kill_one_busy_runner() -> None:
        deadline = time.monotonic() + 120
        while not killed and time.monotonic() < deadline:
            for pid in runner_pids(os.getpid()):
                listening.update(listening_addresses([os.getpid(), *descendants(os.getpid())]))
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                return
            time.sleep(0.01)

    killer = threading.Thread(target=kill_one_busy_runner, daemon=True)
    killer.start()
    results = run_many(jobs, backend="ray", workers=2)
    killer.join(1)

    assert len(killed) == 1
    assert all(r["ok"] for r in results), results
    assert sorted(r["attempts"] for r in results) == [1, 1, 1, 2]
    assert [comparable(r) for r in results] == [comparable(r) for r in local]
    for s in SEEDS:
        assert is_finished(tmp_path / "ray" / f"seed_{s}")
        assert same_tables(tmp_path / "ray" / f"seed_{s}", tmp_path / "local" / f"seed_{s}")
    assert listening and listening <= {"127.0.0.1", "::ffff:127.0.0.1"}  # a throwaway Ray stays on loopback


def test_an_address_where_no_cluster_answers_is_one_clear_line():
    pytest.importorskip("ray")
    from experiment.ray_backend import ClusterError

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # free once closed: nothing listens there
    start = time.monotonic()
    with pytest.raises(ClusterError) as caught:
        run_many([maze_job(0, Path("unused"))], backend="ray", ray_address=f"127.0.0.1:{port}")
    message = str(caught.value)
    assert f"127.0.0.1:{port}" in message and "ray start --head" in message and "\n" not in message
    assert time.monotonic() - start < 30  # no minute of Ray retries (a generous bound, not a timing test)
    with pytest.raises(ClusterError, match="use HOST:PORT"):
        run_many([maze_job(0, Path("unused"))], backend="ray", ray_address="head-node")
    assert isinstance(caught.value, ConnectionError)


def _answer_as_grpc(server: socket.socket) -> None:
    """Greet every connection with an empty HTTP/2 SETTINGS frame, as a gRPC server (Ray's GCS) does."""
    while True:
        try:
            conn, _ = server.accept()
        except OSError:  # the test closed the socket
            return
        with conn:
            conn.sendall(bytes([0, 0, 0, 4, 0, 0, 0, 0, 0]))


def test_a_missing_token_is_one_clear_line_naming_where_ray_looks(tmp_path, monkeypatch):
    pytest.importorskip("ray")
    from experiment.ray_backend import ClusterError

    monkeypatch.delenv("RAY_AUTH_TOKEN", raising=False)
    monkeypatch.delenv("RAY_AUTH_MODE", raising=False)
    with socket.socket() as server:  # something answers as a gRPC server would: the token is what is missing
        server.bind(("127.0.0.1", 0))
        server.listen()
        threading.Thread(target=_answer_as_grpc, args=(server,), daemon=True).start()
        address = f"127.0.0.1:{server.getsockname()[1]}"
        monkeypatch.setenv("RAY_AUTH_TOKEN_PATH", str(tmp_path / "no-such-token"))
        with pytest.raises(ClusterError) as caught:
            run_many([maze_job(0, Path("unused"))], backend="ray", ray_address=address)
        assert address in str(caught.value) and "RAY_AUTH_TOKEN_PATH=" in str(caught.value)
        monkeypatch.delenv("RAY_AUTH_TOKEN_PATH")
        monkeypatch.setenv("HOME", str(tmp_path))
        with pytest.raises(ClusterError) as caught:
            run_many([maze_job(0, Path("unused"))], backend="ray", ray_address=address)
        message = str(caught.value)
        assert address in message and str(tmp_path / ".ray" / "auth_token") in message
        assert "ray get-auth-token" in message and "\n" not in message


def test_a_run_folder_comes_back_whole_or_not_at_all(tmp_path):
    pytest.importorskip("ray")
    from experiment.ray_backend import install, pack

    made = tmp_path / "made"
    (made / "model").mkdir(parents=True)
    (made / "model" / "tables.npz").write_bytes(os.urandom(1000))
    write_result(made, {"seed": 3})
    out = tmp_path / "OUT" / "seed_3"
    out.mkdir(parents=True)
    (out / "stale").write_text("what an earlier attempt left")
    install(pack(made), out)
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == [
        "model",
        "model/tables.npz",
        "result.json",
    ]
    assert (out / "model" / "tables.npz").read_bytes() == (made / "model" / "tables.npz").read_bytes()
    assert json.loads((out / "result.json").read_text()) == {"seed": 3}
    cut = pack(made)[:200]
    with pytest.raises(Exception):  # noqa: B017 - tarfile/zlib raise several types for a torn archive
        install(cut, tmp_path / "OUT" / "seed_4")
    assert sorted(p.name for p in (tmp_path / "OUT").iterdir()) == ["seed_3"]  # no half folder, no staging


def test_an_address_that_answers_but_is_no_ray_head_is_refused_at_once() -> None:
    """ray.init would wait there with no time limit; a web server's port is refused by the check itself."""
    import http.server

    from experiment.ray_backend import ClusterError, check_address

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        with pytest.raises(ClusterError, match="answers, but not as a Ray cluster's head"):
            check_address(f"127.0.0.1:{server.server_address[1]}")
    finally:
        server.shutdown()


def test_an_unreachable_ray_address_from_the_environment_is_named_as_such(monkeypatch) -> None:
    """A sweep without --ray-address goes to Ray's RAY_ADDRESS: an address left exported there (an old
    cluster's) was refused as "no Ray cluster answers at HOST:PORT", naming nothing the user typed."""
    from experiment.ray_backend import ClusterError, check_address

    with socket.socket() as free:
        free.bind(("127.0.0.1", 0))
        address = f"127.0.0.1:{free.getsockname()[1]}"  # bound, not listening: refused
    monkeypatch.setenv("RAY_ADDRESS", address)
    with pytest.raises(ClusterError, match=rf"no Ray cluster answers at {address} \(RAY_ADDRESS, set in the"):
        check_address(address)
    monkeypatch.delenv("RAY_ADDRESS")
    with pytest.raises(ClusterError, match=rf"no Ray cluster answers at {address} \("):
        check_address(address)

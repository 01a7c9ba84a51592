"""The Ray backend: a Ray started in this process, or a `ray start` cluster whose nodes share no disk with
this machine and need not have the project installed.

- The code ships with the job: agents/, envs/ and experiment/ go as the job's `runtime_env` py_modules.
- Each node's worker processes are Ray actors (one per CPU slot), reused from run to run, so TensorFlow
  is imported once per worker. Ray restarts a killed actor (`max_restarts`); the driver redoes the run that
  actor held, counting attempts, and no other run notices.
- An actor writes a run in a temp folder on its own node; the folder's bytes come back with the result and
  are unpacked beside the job's `out` on the driver, then renamed into place, so a folder is whole or absent.
- Ray >= 2.59 authenticates with a token (see docs/cluster.md): a missing token or an address where no
  cluster answers raises `ClusterError` with one line naming the address and what to do.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import socket
import sys
import tarfile
import tempfile
import time
import uuid
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import ray

import agents
import envs
import experiment
from experiment.jobs import TF_THREADS, Job, call_job, death, finished, one_line
from experiment.quiet import fd2_captured

SHIPPED = (agents, envs, experiment)
EXCLUDES = ["__pycache__", "*.pyc", "runs", ".ipynb_checkpoints"]
LOOPBACK_SWITCH = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
"""Ray's own switch for one-machine clusters: at 0, 127.0.0.1 stays 127.0.0.1 (see `_on_loopback`)."""


class ClusterError(ConnectionError):
    """The Ray cluster named cannot be used; the message is one line naming the address and the fix."""


REFUSALS = (ray.exceptions.AuthenticationError, ConnectionError, RuntimeError, ValueError)
"""What `ray.init` raises when it cannot use a cluster; `connected` turns each into one ClusterError line."""


# ---- reaching a cluster ------------------------------------------------------------------------------------


def default_address() -> str | None:
    """The cluster a sweep without --ray-address goes to: Ray's RAY_ADDRESS when it names one, else None (a
    new Ray on this machine). Left to ray.init, None took RAY_ADDRESS or the last `ray start` cluster on
    this machine unchecked, and with --workers failed on Ray's own "num_cpus ... must not be provided"."""
    named = os.environ.get("RAY_ADDRESS", "").strip()
    return named if named not in ("", "local") else None


def check_address(address: str, timeout: float = 3.0) -> None:
    """Fail at once, not after Ray's own minute of retries, where no cluster answers."""
    host, sep, port = address.rpartition(":")
    given = "RAY_ADDRESS" if address == default_address() else "--ray-address"
    if not sep or not host or not port.isdigit():
        raise ClusterError(f"{given} {address!r}: use HOST:PORT, the address `ray start --head` printed")
    where = f"{address} ({given}, set in the environment)" if given == "RAY_ADDRESS" else address
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout) as conn:
            speaks_grpc = os.environ.get("RAY_USE_TLS", "0") not in ("0", "") or _answers_http2(conn)
    except OSError as e:
        raise ClusterError(
            f"no Ray cluster answers at {where} ({e.strerror or e}): start one there with "
            f"`ray start --head --port={port}`, or pass the address it printed"
        ) from None
    if not speaks_grpc:  # ray.init would wait there without a time limit
        raise ClusterError(
            f"{where} answers, but not as a Ray cluster's head (its GCS speaks gRPC): pass the address "
            "`ray start --head` printed"
        )


HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])
"""A client's HTTP/2 connection preface and an empty SETTINGS frame (RFC 9113, 3.4 and 6.5)."""


def _answers_http2(conn: socket.socket) -> bool:
    """Whether the server replies with an HTTP/2 SETTINGS frame, as every gRPC server (Ray's GCS) does."""
    conn.sendall(HTTP2_PREFACE)
    reply = b""
    while len(reply) < 9:
        chunk = conn.recv(9 - len(reply))
        if not chunk:
            return False
        reply += chunk
    return reply[3] == 4  # the frame header's type byte: SETTINGS


def check_token(address: str) -> None:
    """In Ray's order: the token in RAY_AUTH_TOKEN, else in the file RAY_AUTH_TOKEN_PATH names, else in
    ~/.ray/auth_token."""
    if not _token_required() or os.environ.get("RAY_AUTH_TOKEN", "").strip():
        return
    named = os.environ.get("RAY_AUTH_TOKEN_PATH")
    path = Path(named).expanduser() if named else Path.home() / ".ray" / "auth_token"
    try:
        if path.read_text().strip():
            return
    except OSError:
        pass
    where = f"RAY_AUTH_TOKEN_PATH={named} is not a readable token file" if named else f"no token in {path}"
    raise ClusterError(
        f"cannot authenticate to the Ray cluster at {address}: {where}; copy the head's token "
        "(`ray get-auth-token` on the head) to ~/.ray/auth_token or point RAY_AUTH_TOKEN_PATH at it"
    )


def _token_required() -> bool:
    try:
        from ray._raylet import AuthenticationMode, get_authentication_mode
    except ImportError:  # a Ray from before token authentication
        return False
    return get_authentication_mode() == AuthenticationMode.TOKEN


def runtime_env() -> dict[str, Any]:
    """The project's packages, as folders on this machine, for Ray to upload once (it keys them by hash)."""
    return {
        "py_modules": [str(Path(module.__file__).parent) for module in SHIPPED],
        "excludes": EXCLUDES,
        "env_vars": {**TF_THREADS, "TF_CPP_MIN_LOG_LEVEL": "2"},
    }


@contextmanager
def connected(address: str | None, workers: int | None) -> Iterator[None]:
    """Ray, initialised here for the length of the block. A caller that has initialised Ray itself keeps
    its own: then the code ships only if its runtime_env ships it (see `runtime_env`)."""
    if ray.is_initialized():
        yield
        return
    options: dict[str, Any] = {
        "runtime_env": runtime_env(),
        "log_to_driver": False,
        "configure_logging": False,
    }
    if address is None:
        with _on_loopback():  # "local": a new Ray, never one that `ray start` left running here
            ray.init(address="local", num_cpus=workers, include_dashboard=False, **options)
            try:
                yield
            finally:
                ray.shutdown()
        return
    check_address(address)
    check_token(address)
    try:  # Ray's C++ client logs a refused token on fd 2 too: our one line says it, so it is dropped
        with fd2_captured(replay=lambda error: not isinstance(error, REFUSALS)):
            ray.init(address=address, **options)
    except ray.exceptions.AuthenticationError as e:
        said = str(e).splitlines()[0].split(". ")[0]  # Ray's first sentence; the rest is its long advice
        raise ClusterError(
            f"the Ray cluster at {address} refused our token ({said}): use the head's "
            "token (`ray get-auth-token` on the head) in ~/.ray/auth_token or RAY_AUTH_TOKEN_PATH"
        ) from None
    except REFUSALS as e:
        raise ClusterError(f"cannot connect to the Ray cluster at {address}: {one_line(e)}") from None
    try:
        yield
    finally:
        ray.shutdown()


@contextmanager
def _on_loopback() -> Iterator[None]:
    """A throwaway one-machine Ray need listen on nothing but loopback. On Linux Ray swaps 127.0.0.1 for the
    machine's routable address and its servers listen on every interface, unless its one-machine switch is 0.
    Ray reads the switch when first imported, so the module's copy is set too."""
    constants = sys.modules.get("ray._private.ray_constants")
    saved_env, saved_flag = os.environ.get(LOOPBACK_SWITCH), getattr(constants, "ENABLE_RAY_CLUSTER", None)
    os.environ[LOOPBACK_SWITCH] = "0"
    if saved_flag is not None:
        constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        if saved_flag is not None:
            constants.ENABLE_RAY_CLUSTER = saved_flag
        if saved_env is None:
            os.environ.pop(LOOPBACK_SWITCH, None)
        else:
            os.environ[LOOPBACK_SWITCH] = saved_env


# ---- the workers -------------------------------------------------------------------------------------------


class Runner:
    """One reused worker process. Its runs go to a folder of its own on its node, emptied on (re)start, so
    what a killed attempt left is gone before the redo, and nothing assumes a disk shared with the driver."""

    def __init__(self) -> None:
        actor = ray.get_runtime_context().get_actor_id()
        self.home = Path(tempfile.gettempdir()) / f"experiment-ray-{actor}"
        shutil.rmtree(self.home, ignore_errors=True)
        self.home.mkdir(parents=True)

    def run(self, fn: str, kwargs: dict[str, Any], with_folder: bool) -> tuple[dict[str, Any], bytes | None]:
        folder = self.home / "run"
        shutil.rmtree(folder, ignore_errors=True)
        result = call_job(fn, {**kwargs, "out": str(folder)} if with_folder else kwargs)
        data = pack(folder) if with_folder and folder.is_dir() else None
        shutil.rmtree(folder, ignore_errors=True)
        return result, data

    def ready(self) -> bool:
        return True

    def close(self) -> None:
        shutil.rmtree(self.home, ignore_errors=True)


def pack(folder: Path) -> bytes:
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz", compresslevel=1) as tar:
        tar.add(folder, arcname=".")
    return buffer.getvalue()


def install(data: bytes, out: str | os.PathLike) -> None:
    """Unpack a run folder beside `out`, then rename it into place: `out` is the whole folder or nothing."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = out.with_name(f".{out.name}.incoming-{uuid.uuid4().hex[:8]}")
    staging.mkdir()
    try:
        with tarfile.open(fileobj=io.BytesIO(data), mode="r:*") as tar:
            tar.extractall(staging, filter="data")  # no absolute paths, no links out of the folder
        if out.is_dir() and not out.is_symlink():
            shutil.rmtree(out)  # what an earlier, unfinished attempt left
        elif out.exists() or out.is_symlink():
            out.unlink()
        staging.rename(out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


# ---- the sweep ---------------------------------------------------------------------------------------------

RESTART_WAIT = float(os.environ.get("KAC_RAY_RESTART_WAIT", "120"))
"""Seconds a sweep with no run going waits for a dead worker to come back (Ray restarts it where a CPU is
free; with every node gone its restart waits forever) before it stops with ClusterError."""


def run(
    jobs: list[Job],
    *,
    workers: int | None,
    retries: int,
    address: str | None,
    on_done: Callable[[int, dict[str, Any]], None] | None,
) -> list[dict[str, Any]]:
    address = address or default_address()
    with connected(address, workers):
        cpus = int(ray.cluster_resources().get("CPU", 0))
        slots = min(workers or cpus, cpus)  # an actor beyond the CPUs would wait forever with its run
        if slots < 1:
            raise ClusterError(
                f"the Ray cluster at {address or 'this machine'} has no CPU to run on: join a worker node "
                "(`ray start --address=HEAD:PORT` on it)"
            )
        actor_class = ray.remote(num_cpus=1, max_restarts=-1, max_task_retries=0)(Runner)
        actors = [actor_class.remote() for _ in range(min(slots, len(jobs)))]
        try:
            return _dispatch(jobs, actors, retries, on_done)
        finally:
            with contextlib.suppress(ray.exceptions.RayError):  # a dead actor has nothing left to clean
                ray.get([a.close.remote() for a in actors], timeout=10)
            for actor in actors:
                ray.kill(actor, no_restart=True)


def _dispatch(jobs, actors, retries, on_done) -> list[dict[str, Any]]:
    """One run at a time per actor. A run whose actor died goes to the front of the queue; the actor (which
    Ray restarts) gets work again only once it answers `ready`, so a call that meets it mid-restart, and so
    never ran, is not charged to any run as an attempt."""
    todo = deque(range(len(jobs)))
    attempts = [0] * len(jobs)
    results: list[dict[str, Any] | None] = [None] * len(jobs)
    idle = list(actors)
    running: dict[Any, tuple[Any, int]] = {}
    waking: dict[Any, Any] = {}  # ready() call -> its actor, after a death
    stalled: float | None = None  # since when no run has been going
    while todo or running:
        while todo and idle:
            actor, index = idle.pop(), todo.popleft()
            attempts[index] += 1
            job = jobs[index]
            running[actor.run.remote(job.fn, job.kwargs, job.out is not None)] = (actor, index)
        gone = "every Ray worker of this sweep is gone and none came back"
        if not running and not idle and not waking:
            raise ClusterError(gone)
        if running:
            stalled = None
        elif stalled is None:  # the clock starts when the last run stops, however long it ran
            stalled = time.monotonic()
        wait = None if stalled is None else max(0.0, RESTART_WAIT - (time.monotonic() - stalled))
        ready, _ = ray.wait([*running, *waking], num_returns=1, timeout=wait)
        if not ready:  # only restarts pending, for RESTART_WAIT: no node left that can run one
            raise ClusterError(f"{gone} within {RESTART_WAIT:g} s: add a node, then --resume the sweep")
        [ref] = ready
        if ref in waking:
            actor = waking.pop(ref)
            try:
                ray.get(ref)
                idle.append(actor)
            except ray.exceptions.RayError:
                time.sleep(0.05)  # still restarting: ask again shortly
                waking[actor.ready.remote()] = actor
            continue
        actor, index = running.pop(ref)
        try:
            result, data = ray.get(ref)
        except ray.exceptions.RayTaskError as e:  # the Runner itself raised (e.g. its disk is full)
            result, data = {"ok": False, "error": one_line(e.as_instanceof_cause())}, None
            idle.append(actor)
        except ray.exceptions.RayError as e:  # the worker process or its node died
            waking[actor.ready.remote()] = actor
            if attempts[index] <= retries:
                todo.appendleft(index)
                continue
            result, data = death(f"ray: {type(e).__name__}", attempts[index]), None
        else:
            idle.append(actor)
        if data is not None:
            install(data, jobs[index].out)
        results[index] = finished(jobs[index], result, attempts[index])
        if on_done is not None:
            on_done(index, results[index])
    return results  # type: ignore[return-value]

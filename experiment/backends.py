"""Where a sweep's runs execute: a pool of local worker processes, or Ray (started here or a `ray start`
cluster, see experiment/ray_backend.py). Both keep one promise:

- a job that raises (its own fault: bad hyperparameters, NaN) is reported failed with its error, not retried;
- a worker process that dies (the OOM killer's SIGKILL, a segfault) costs only the job it held: that job is
  redone from an empty folder up to `retries` more times; jobs on other workers neither notice nor pay;
- workers are reused from job to job, since a TensorFlow import costs seconds, and run TensorFlow on one
  intra-op and one inter-op thread so every backend computes the same floats.

`concurrent.futures.ProcessPoolExecutor` is not used: when one of its workers dies it cannot say which job
that worker held and fails them all (BrokenProcessPool). The pool below watches each worker's sentinel.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import multiprocessing
import os
import shutil
import signal
from collections import deque
from collections.abc import Callable
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

from experiment.jobs import TF_THREADS, Job, call_job, death, finished, job_kwargs

__all__ = ["BACKENDS", "TF_THREADS", "Job", "run_many"]

BACKENDS = ("local", "ray")
OnDone = Callable[[int, dict[str, Any]], None]


def run_many(
    jobs: list[Job],
    *,
    backend: str = "local",
    workers: int | None = None,
    retries: int = 2,
    ray_address: str | None = None,
    on_done: OnDone | None = None,
) -> list[dict[str, Any]]:
    """Results in job order: {"ok": True, **fn_result} or {"ok": False, "error": "<one line>"}; each also has
    "attempts". `on_done(index, result)` is called as each job finishes, in the order they finish."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise ValueError(f"retries must be an integer >= 0, got {retries!r}")
    for job in jobs:
        module, sep, name = job.fn.partition(":")
        if not (sep and module and name):
            raise ValueError(f"job function {job.fn!r}: use 'module:function'")
    if not jobs:
        return []
    if backend == "ray":
        try:
            from experiment import ray_backend
        except ModuleNotFoundError as e:
            if e.name != "ray":
                raise
            raise ValueError('the ray backend needs Ray: pip install -e ".[ray]"') from None
        return ray_backend.run(jobs, workers=workers, retries=retries, address=ray_address, on_done=on_done)
    return _LocalPool(jobs, workers or os.cpu_count() or 1, retries, on_done).run()


def remove_folder(out: str | None) -> None:
    """Before an attempt: whatever a killed attempt left there must not leak into the redo."""
    if out is not None and os.path.lexists(out):
        shutil.rmtree(out) if Path(out).is_dir() and not Path(out).is_symlink() else os.unlink(out)


# ---- the local pool ---------------------------------------------------------------------------------------


def _serve(conn: Connection) -> None:
    """A worker's life: take (index, fn, kwargs), send back (index, result), until told None."""
    _die_with_the_driver()
    for key, value in TF_THREADS.items():
        os.environ.setdefault(key, value)  # before any job imports TensorFlow
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):  # the driver is gone
            return
        if task is None:
            return
        index, fn, kwargs = task
        conn.send((index, call_job(fn, kwargs)))


def _die_with_the_driver() -> None:
    """Linux: the kernel kills this worker when the driver dies, even by SIGKILL. Otherwise an orphan would
    finish its run and write into a folder that a `--resume` of the same sweep is redoing."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the worker still stops at its next recv()
        pass
    if os.getppid() == 1:  # the driver died before the call above
        os._exit(1)


class _Worker:
    def __init__(self, context: multiprocessing.context.SpawnContext):
        self.conn, child = context.Pipe()
        self.process = context.Process(target=_serve, args=(child,), daemon=True, name="experiment-worker")
        self.process.start()
        child.close()
        self.job: int | None = None

    def stop(self, timeout: float = 5.0) -> None:
        with contextlib.suppress(OSError):
            self.conn.send(None)
        self.process.join(timeout)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()


class _LocalPool:
    """Spawned (not forked: TensorFlow's threads do not survive a fork) workers, each reused for many jobs."""

    def __init__(self, jobs: list[Job], workers: int, retries: int, on_done: OnDone | None):
        self.jobs, self.retries, self.on_done = jobs, retries, on_done
        self.size = min(workers, len(jobs))
        self.todo = deque(range(len(jobs)))
        self.attempts = [0] * len(jobs)
        self.results: list[dict[str, Any] | None] = [None] * len(jobs)
        self.workers: list[_Worker] = []
        self.context = multiprocessing.get_context("spawn")

    def run(self) -> list[dict[str, Any]]:
        try:
            while self.todo or self._busy():
                self._hand_out()
                busy = self._busy()
                ready = wait([w.conn for w in busy] + [w.process.sentinel for w in busy])
                for worker in busy:
                    if worker.conn in ready or worker.process.sentinel in ready:
                        self._collect(worker)
        except BaseException:  # Ctrl-C, or on_done raised: the runs in flight are abandoned, not awaited
            for worker in self.workers:
                worker.process.kill()
            raise
        finally:
            for worker in self.workers:
                worker.stop()
        return self.results  # type: ignore[return-value] - every slot is filled when todo and busy are empty

    def _busy(self) -> list[_Worker]:
        return [w for w in self.workers if w.job is not None]

    def _hand_out(self) -> None:
        while self.todo:
            worker = next((w for w in self.workers if w.job is None), None)
            if worker is None:
                if len(self.workers) >= self.size:
                    return
                worker = _Worker(self.context)
                self.workers.append(worker)
            index = self.todo.popleft()
            job = self.jobs[index]
            remove_folder(job.out)
            try:
                worker.conn.send((index, job.fn, job_kwargs(job, job.out)))
            except OSError:  # it died idle, between two jobs: no job's fault, nothing charged
                self._replace(worker)
                self.todo.appendleft(index)
                continue
            worker.job = index
            self.attempts[index] += 1

    def _collect(self, worker: _Worker) -> None:
        index = worker.job
        assert index is not None
        try:
            if worker.conn.poll():  # a result sent just before dying still counts
                sent, result = worker.conn.recv()
                assert sent == index
                worker.job = None
                self._finish(index, result)
                return
            if worker.process.is_alive():  # woken, yet nothing to read and still running: nothing happened
                return
        except (EOFError, OSError):  # its end of the pipe closed: it is dying
            worker.process.join(5.0)
            if worker.process.is_alive():
                worker.process.kill()
        self._replace(worker)
        if self.attempts[index] <= self.retries:
            self.todo.appendleft(index)  # redo it next, from an empty folder
        else:
            self._finish(index, death(_exit_how(worker.process.exitcode), self.attempts[index]))

    def _replace(self, worker: _Worker) -> None:
        worker.process.join()
        worker.conn.close()
        self.workers.remove(worker)

    def _finish(self, index: int, result: dict[str, Any]) -> None:
        self.results[index] = finished(self.jobs[index], result, self.attempts[index])
        if self.on_done is not None:
            self.on_done(index, self.results[index])  # type: ignore[arg-type]


def _exit_how(code: int | None) -> str:
    if code is not None and code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"

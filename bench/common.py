"""What the benchmarks share: a process per measurement, threads pinned alike, a pausable clock, the machine.

A measurement runs as `python bench/<script>.py --worker '<json task>'` in a fresh process, so no run inherits
another's warm caches, traced graphs or allocator state, and a crash costs one row, not the benchmark. The
worker pins its framework's threads before the framework is imported (`pin_threads`) and prints its result as
the last line of stdout, one JSON object, which the parent reads back.

Nothing here imports TensorFlow or torch: the parent process never loads either.
"""

from __future__ import annotations

import concurrent.futures
import inspect
import json
import os
import signal
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from machine_info import machine, package_version  # noqa: F401  (re-exported: common.machine())

BENCH = Path(__file__).resolve().parent
OUT = BENCH / "out"
"""Raw results, logs and profiles of a run (gitignored)."""


# ---- one process per measurement ---------------------------------------------------------------------


def worker_env(threads: int) -> dict[str, str]:
    """A worker's environment: `threads` for whichever framework it runs (OpenMP/MKL for torch), no GPU."""
    env = dict(os.environ)
    env.update(
        OMP_NUM_THREADS=str(threads),
        MKL_NUM_THREADS=str(threads),
        TF_NUM_INTRAOP_THREADS=str(threads),
        TF_NUM_INTEROP_THREADS=str(threads),
        TF_CPP_MIN_LOG_LEVEL="2",
        CUDA_VISIBLE_DEVICES="",
        PYTHONHASHSEED="0",
    )
    return env


_CHILDREN: set[subprocess.Popen] = set()
"""The worker processes running now: stopped with the benchmark (stop_children_with_me)."""


def run_worker(
    script: Path, task: dict[str, Any], timeout: float, pythonpath: str | None = None
) -> dict[str, Any]:
    """Run one measurement in its own process; a failure becomes {"error": reason} instead of an exception.

    `task["threads"]` (default 1) is the thread count of the framework the worker runs. `pythonpath`, when
    given, replaces PYTHONPATH, so the worker imports `agents` from another tree (an older commit's).
    """
    cmd = [sys.executable, str(script), "--worker", json.dumps(task)]
    env = worker_env(task.get("threads", 1))
    if pythonpath is not None:
        env["PYTHONPATH"] = pythonpath
    started = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _CHILDREN.add(proc)
    try:
        stdout, stderr = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        return {**task, "error": f"timed out after {timeout:.0f} s", "process_seconds": timeout}
    finally:
        if proc.poll() is None:  # the benchmark itself is stopping: take the worker with it
            proc.kill()
        _CHILDREN.discard(proc)
    wall = time.perf_counter() - started
    lines = stdout.strip().splitlines()
    if proc.returncode == 0 and lines:
        try:
            return {**task, **json.loads(lines[-1]), "process_seconds": wall}
        except json.JSONDecodeError:
            pass
    err = [line for line in stderr.strip().splitlines() if line.strip()]
    status = (
        f"killed by signal {-proc.returncode}" if proc.returncode < 0 else f"exit status {proc.returncode}"
    )
    last = f": {err[-1][:300]}" if err else ""
    return {**task, "error": status + last, "process_seconds": wall}


def stop_children_with_me() -> None:
    """On SIGTERM or SIGHUP, kill the running workers and exit (143): a stopped benchmark leaves no orphan
    training on, and its raw results keep every measurement finished so far (see --resume)."""

    def stop(signum: int, frame: Any) -> None:
        for proc in list(_CHILDREN):
            proc.kill()
        raise SystemExit(128 + signum)

    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, stop)


def worker_main(tasks: dict[str, Callable[..., dict[str, Any]]]) -> None:
    """Entry point of a worker process: `--worker '{"task": name, ...}'` runs tasks[name](**rest)."""
    task = json.loads(sys.argv[sys.argv.index("--worker") + 1])
    fn = tasks[task.pop("task")]
    wanted = inspect.signature(fn).parameters  # a task also carries labels (side, ...) for the report
    print(json.dumps(fn(**{k: v for k, v in task.items() if k in wanted})))


def pin_threads(framework: str, threads: int) -> dict[str, int]:
    """Set the framework's intra- and inter-op thread counts before it runs any op; return what it reports.

    Both frameworks create their thread pools at the first op, so this runs right after the import, before
    anything else of the worker (worker_env has set the matching environment variables too).
    """
    if framework == "torch":
        import torch

        torch.set_num_threads(threads)
        torch.set_num_interop_threads(threads)
        return {
            "torch_threads": torch.get_num_threads(),
            "torch_interop_threads": torch.get_num_interop_threads(),
        }
    import tensorflow as tf

    tf.config.threading.set_intra_op_parallelism_threads(threads)
    tf.config.threading.set_inter_op_parallelism_threads(threads)
    tf.config.set_visible_devices([], "GPU")
    return {
        "tf_intra_op_threads": tf.config.threading.get_intra_op_parallelism_threads(),
        "tf_inter_op_threads": tf.config.threading.get_inter_op_parallelism_threads(),
    }


class Stopwatch:
    """Training seconds only: started before the agent is built, paused around every evaluation."""

    def __init__(self) -> None:
        self.total = 0.0
        self._since: float | None = None

    def start(self) -> None:
        if self._since is None:
            self._since = time.perf_counter()

    @property
    def running(self) -> bool:
        return self._since is not None

    def stop(self) -> float:
        if self._since is not None:
            self.total += time.perf_counter() - self._since
            self._since = None
        return self.total


# ---- seeds, and a queue of measurements ---------------------------------------------------------------

REPORT_SEEDS_FROM = 1000
"""docs/evaluation.md: seeds below 1000 are for tuning, 1000 and up for reported figures."""


def parse_seeds(text: str) -> list[int]:
    """'1000-1002,1010' -> [1000, 1001, 1002, 1010]; SystemExit (status 2, one line) on bad input."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            low, _, high = part.strip().partition("-")
            seeds += range(int(low), int(high or low) + 1)
    except ValueError:
        fail(f"bad seed list {text!r}: use e.g. 1000-1019 or 1000,1003")
    if not seeds or len(set(seeds)) != len(seeds):
        fail(f"bad seed list {text!r}: empty, a reversed range or a repeated seed")
    return seeds


def require_seeds(seeds: list[int], purpose: str) -> list[int]:
    """Refuse tuning seeds in a report (`purpose="report"`) and report seeds in tuning (`"tuning"`)."""
    if purpose == "report" and min(seeds) < REPORT_SEEDS_FROM:
        fail(
            f"seeds below {REPORT_SEEDS_FROM} ({min(seeds)}) are tuning seeds: reported figures use seeds "
            f">= {REPORT_SEEDS_FROM} (docs/evaluation.md)"
        )
    if purpose == "tuning" and max(seeds) >= REPORT_SEEDS_FROM:
        fail(
            f"seeds >= {REPORT_SEEDS_FROM} ({max(seeds)}) are report seeds: tune on seeds below "
            f"{REPORT_SEEDS_FROM} only (docs/evaluation.md)"
        )
    return seeds


def require_positive(args: Any, *names: str) -> None:
    """Exit 2 naming the first of the options (counts, seconds, scales) given a value <= 0: suite.py's
    --steps 0 meant the rows' own budgets (hours of them), tune.py's --budget 0 a run of no steps, --every
    below 0 hung SB3's evaluations."""
    for name in names:
        value = getattr(args, name)
        if value is not None and value <= 0:
            fail(f"--{name.replace('_', '-')} takes a positive number, got {value}")


def fail(message: str) -> None:
    """A bad command line: one line on stderr, exit status 2."""
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)


def run_many(
    jobs: list[dict[str, Any]], parallel: int, on_result: Callable[[dict[str, Any], dict[str, Any]], str]
) -> None:
    """Run jobs in their order, `parallel` at a time, each in its own process, logging progress and an ETA.

    A job is {"script", "task", "timeout", "label", "group", "size"} and optionally "pythonpath".
    `on_result(job, result)` runs in this thread as each job ends (save the raw results there) and returns
    the summary to log. The ETA guesses a pending job's seconds as its size times the median seconds per
    unit of size of the finished jobs of its group (of all finished jobs while its group has none).
    """
    started, begun, done = time.perf_counter(), {}, []  # done: (group, size, seconds)

    def one(i: int) -> dict[str, Any]:
        begun[i] = time.perf_counter()
        job = jobs[i]
        return run_worker(job["script"], job["task"], job["timeout"], job.get("pythonpath"))

    def eta(pending: set[int]) -> str:
        def rate(group: Any) -> float | None:
            own = [s / max(n, 1) for g, n, s in done if g == group]
            return statistics.median(own or [s / max(n, 1) for _, n, s in done]) if done else None

        guesses = []
        for i in pending:
            r = rate(jobs[i]["group"])
            if r is None:
                return "?"
            ran = time.perf_counter() - begun[i] if i in begun else 0.0
            guesses.append(max(r * jobs[i]["size"] - ran, 0.0))
        return _hms(sum(guesses) / parallel)

    with concurrent.futures.ThreadPoolExecutor(max_workers=parallel) as pool:
        futures = {pool.submit(one, i): i for i in range(len(jobs))}
        pending = set(futures.values())
        try:
            for future in concurrent.futures.as_completed(futures):
                i = futures[future]
                pending.discard(i)
                result = future.result()
                seconds = result.get("process_seconds", time.perf_counter() - begun[i])
                done.append((jobs[i]["group"], jobs[i]["size"], seconds))
                summary = on_result(jobs[i], result)
                log(
                    f"{len(done)}/{len(jobs)} {jobs[i]['label']}: {summary} ({seconds:,.0f} s) | "
                    f"elapsed {_hms(time.perf_counter() - started)}, ETA {eta(pending)}"
                )
        except BaseException:  # Ctrl-C, or SystemExit from stop_children_with_me
            pool.shutdown(wait=False, cancel_futures=True)
            for proc in list(_CHILDREN):
                proc.kill()
            raise


def _hms(seconds: float) -> str:
    s = int(seconds)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


# ---- the machine and the numbers ---------------------------------------------------------------------


def spread(values: list[float]) -> tuple[float, float, float] | None:
    """(median, min, max), or None for no values."""
    return (statistics.median(values), min(values), max(values)) if values else None


def fmt_spread(values: list[float], digits: int = 0, scale: float = 1.0) -> str:
    """'median (min-max)' of `values` divided by `scale`; '-' for none."""
    s = spread([v / scale for v in values])
    if s is None:
        return "-"
    med, lo, hi = (f"{x:,.{digits}f}" for x in s)
    return med if len(values) == 1 else f"{med} ({lo}-{hi})"


def md_table(headers: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join(" --- " for _ in headers) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def save_json(path: Path, data: Any) -> None:
    """Write atomically, so a benchmark killed mid-write keeps the previous raw results readable."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=1))
    tmp.replace(path)


def load_json(path: Path) -> Any:
    return json.loads(Path(path).read_text())


def refuse_to_overwrite(path: Path, key: str, hint: str) -> None:
    """Exit 2 before a run whose output file already holds finished measurements (under `key`)."""
    if not path.is_file():
        return
    try:
        finished = load_json(path).get(key)
    except (ValueError, AttributeError):  # not JSON, or not a dict: not ours to overwrite either
        fail(f"{path} exists and is not a results file: move it away or give another path")
    if finished:
        fail(f"{path} holds finished measurements: {hint}, or delete the file to start over")


def log(message: str) -> None:
    print(f"[{datetime.now(timezone.utc):%H:%M:%S}] {message}", flush=True)


def ratio_text(ratio: float, bound: float) -> str:
    """'0.504x', not '0.50x', beside a bound of 0.5: the decimals that tell a ratio from its bound."""
    digits = 2
    while digits < 4 and ratio != bound and f"{ratio:.{digits}f}" == f"{bound:.{digits}f}":
        digits += 1
    return f"{ratio:.{digits}f}x"

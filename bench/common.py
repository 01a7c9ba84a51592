"""What the benchmarks share: a process per measurement, threads pinned alike, a pausable clock, the machine.

A measurement runs as `python bench/<script>.py --worker '<json task>'` in a fresh process, so no run inherits
another's warm caches, traced graphs or allocator state, and a crash costs one row, not the benchmark. The
worker pins its framework's threads before the framework is imported (`pin_threads`) and prints its result as
the last line of stdout, one JSON object, which the parent reads back.

Nothing here imports TensorFlow or torch: the parent process never loads either.
"""

from __future__ import annotations

import inspect
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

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


def run_worker(script: Path, task: dict[str, Any], timeout: float) -> dict[str, Any]:
    """Run one measurement in its own process; a failure becomes {"error": reason} instead of an exception.

    `task["threads"]` (default 1) is the thread count of the framework the worker runs.
    """
    cmd = [sys.executable, str(script), "--worker", json.dumps(task)]
    started = time.perf_counter()
    try:
        proc = subprocess.run(
            cmd,
            env=worker_env(task.get("threads", 1)),
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )
    except subprocess.TimeoutExpired:
        return {**task, "error": f"timed out after {timeout:.0f} s"}
    wall = time.perf_counter() - started
    lines = proc.stdout.strip().splitlines()
    if proc.returncode == 0 and lines:
        try:
            return {**task, **json.loads(lines[-1]), "process_seconds": wall}
        except json.JSONDecodeError:
            pass
    err = [line for line in proc.stderr.strip().splitlines() if line.strip()]
    return {**task, "error": err[-1][:300] if err else f"exit status {proc.returncode}"}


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

    def stop(self) -> float:
        if self._since is not None:
            self.total += time.perf_counter() - self._since
            self._since = None
        return self.total


# ---- the machine and the numbers ---------------------------------------------------------------------


def package_version(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return "not installed"


def machine() -> dict[str, Any]:
    """What the results.md header says about where and with what the numbers were taken."""
    cpu = "unknown"
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    return {
        "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "nproc": os.cpu_count(),
        "cpu": cpu,
        "os": platform.platform(),
        "python": platform.python_version(),
        **{
            pkg: package_version(pkg)
            for pkg in ("tensorflow", "keras", "torch", "stable-baselines3", "gymnasium", "numpy")
        },
        "load_average_at_start": os.getloadavg() if hasattr(os, "getloadavg") else None,
    }


def spread(values: list[float]) -> tuple[float, float, float] | None:
    """(median, min, max), or None for no values."""
    if not values:
        return None
    return statistics.median(values), min(values), max(values)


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


def log(message: str) -> None:
    print(f"[{datetime.now(timezone.utc):%H:%M:%S}] {message}", flush=True)

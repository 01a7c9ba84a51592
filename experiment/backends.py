"""Where a sweep's runs go (placeholder until the fault-tolerant backends land): a local pool or Ray.

`run_many(jobs, ...)` runs `fn(**kwargs)` of every Job and returns results in job order, each with "ok".
"""

from __future__ import annotations

import importlib
import os
import socket
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from multiprocessing import get_context
from typing import Any
from urllib.parse import urlparse


@dataclass
class Job:
    fn: str
    """"module:function", importable by the worker."""
    kwargs: dict[str, Any] = field(default_factory=dict)
    out: str | None = None
    """The run folder on the driver's machine where the results must end up."""


def _call(fn: str, kwargs: dict[str, Any], out: str | None) -> dict[str, Any]:
    os.environ.setdefault("TF_NUM_INTRAOP_THREADS", "1")  # the same in every backend: same floats
    os.environ.setdefault("TF_NUM_INTEROP_THREADS", "1")
    module, name = fn.split(":")
    try:
        target = getattr(importlib.import_module(module), name)
        result = target(**kwargs, **({"out": out} if out is not None else {}))
        return {"ok": True, **result, "attempts": 1}
    except Exception as e:  # reported with the run by the caller, never raised
        last = traceback.format_exception_only(type(e), e)[-1].strip()
        return {"ok": False, "error": last, "attempts": 1}


def check_ray_address(address: str, timeout: float = 3.0) -> None:
    """Fail fast and clearly when the cluster is not there, instead of waiting on Ray's own retries."""
    parsed = urlparse(address if "://" in address else f"ray://{address}")
    if parsed.hostname is None or parsed.port is None:
        raise ValueError(f"--ray-address {address!r}: use HOST:PORT or ray://HOST:PORT")
    try:
        with socket.create_connection((parsed.hostname, parsed.port), timeout=timeout):
            pass
    except OSError as e:
        raise ConnectionError(f"cannot reach a Ray cluster at {address}: {e.strerror or e}") from None


def run_many(
    jobs: list[Job],
    *,
    backend: str = "local",
    workers: int | None = None,
    retries: int = 2,
    ray_address: str | None = None,
    on_done: Callable[[int, dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    if backend == "local":
        results: list[dict[str, Any] | None] = [None] * len(jobs)
        n = min(workers or os.cpu_count() or 1, len(jobs))
        with ProcessPoolExecutor(max_workers=n, mp_context=get_context("spawn")) as pool:
            futures = {pool.submit(_call, j.fn, j.kwargs, j.out): i for i, j in enumerate(jobs)}
            for future in as_completed(futures):
                i = futures[future]
                try:
                    results[i] = future.result()
                except Exception as e:
                    results[i] = {
                        "ok": False,
                        "error": f"worker died: {type(e).__name__}: {e}",
                        "attempts": 1,
                    }
                if on_done is not None:
                    on_done(i, results[i])
        return results  # type: ignore[return-value]
    if backend != "ray":
        raise ValueError(f"unknown backend {backend!r}; choose local or ray")
    try:
        import ray
    except ImportError:
        raise ValueError(
            "--backend ray needs Ray: pip install -e \".[ray]\" (or pip install 'ray>=2.9')"
        ) from None
    if ray_address:
        check_ray_address(ray_address)
    started = not ray.is_initialized()
    if started:
        ray.init(address=ray_address, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_call)
        refs = [remote.remote(j.fn, j.kwargs, j.out) for j in jobs]
        out: list[dict[str, Any]] = []
        for i, ref in enumerate(refs):
            out.append(ray.get(ref))
            if on_done is not None:
                on_done(i, out[-1])
        return out
    finally:
        if started:
            ray.shutdown()

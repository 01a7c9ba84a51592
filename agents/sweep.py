"""Many runs at once: seeds and grids, a local process pool or Ray, and statistics that do not flatter.

Each run is an ordinary single run in a fresh worker process, so a run's result does not depend on the
backend or on which other runs shared the pool. Aggregates follow Agarwal et al. (2021), "Deep RL at the
edge of the statistical precipice": the interquartile mean and a bootstrap 95% confidence interval
alongside mean and median.
"""

from __future__ import annotations

import itertools
import json
import os
import socket
import sys
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

from agents import plots
from agents import runs as runs_mod
from experiment.stats import aggregate, bootstrap_ci, iqm  # noqa: F401 - re-exported for the tests

# ---- what to run ----------------------------------------------------------------------------------------


def parse_seeds(text: str) -> list[int]:
    """ "0-4" -> [0, 1, 2, 3, 4]; "1,3,7" -> [1, 3, 7]; the two mixed: "0-2,9"."""
    seeds: list[int] = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        try:
            if "-" in part[1:]:
                lo, hi = (int(x) for x in part.split("-", 1))
                if hi < lo:
                    raise ValueError
                seeds.extend(range(lo, hi + 1))
            else:
                seeds.append(int(part))
        except ValueError:
            raise ValueError(f"--seeds {text!r}: use a range such as 0-4 or a list such as 1,3,7") from None
    if not seeds:
        raise ValueError(f"--seeds {text!r} names no seed")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds {text!r} names a seed twice")
    return seeds


def parse_grid(items: Sequence[str]) -> list[dict[str, str]]:
    """["lr=0.1,0.5", "gamma=0.9,0.99"] -> the product, one dict of KEY -> value text per grid point."""
    axes: list[tuple[str, list[str]]] = []
    for item in items:
        key, sep, values = item.partition("=")
        options = [v.strip() for v in values.split(",") if v.strip()]
        if not sep or not key.strip() or not options:
            raise ValueError(f"--grid {item!r}: use KEY=V1,V2,...")
        if key.strip() in dict(axes):
            raise ValueError(f"--grid names {key.strip()!r} twice")
        axes.append((key.strip(), options))
    return [
        dict(zip([k for k, _ in axes], combo, strict=True))
        for combo in itertools.product(*[v for _, v in axes])
    ]


def point_name(point: dict[str, str]) -> str:
    """The folder of a grid point: "lr=0.1,gamma=0.9" (empty for the no-grid case)."""
    return ",".join(f"{k}={v}" for k, v in point.items())


# ---- where the runs go ----------------------------------------------------------------------------------


def _guarded(fn: Callable[..., dict[str, Any]], job: dict[str, Any]) -> dict[str, Any]:
    """Run one job; a failure becomes a result naming the error, so it cannot sink the others."""
    os.environ.setdefault("TF_NUM_INTRAOP_THREADS", "1")  # the same in every backend: same floats
    os.environ.setdefault("TF_NUM_INTEROP_THREADS", "1")
    try:
        return {"ok": True, **fn(**job)}
    except Exception as e:  # reported with the run's seed by the caller, never raised
        last = traceback.format_exception_only(type(e), e)[-1].strip()
        return {"ok": False, "error": last}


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
    fn: Callable[..., dict[str, Any]],
    jobs: list[dict[str, Any]],
    backend: str = "local",
    workers: int | None = None,
    ray_address: str | None = None,
    on_done: Callable[[int, dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Run `fn(**job)` for every job; results in job order, each with "ok" and either fn's dict or "error".

    `fn` must be importable by name (a module-level function) so that spawned workers and Ray find it.
    """
    if backend == "local":
        return _run_local(fn, jobs, workers or os.cpu_count() or 1, on_done)
    if backend == "ray":
        return _run_ray(fn, jobs, ray_address, on_done)
    raise ValueError(f"unknown backend {backend!r}; choose local or ray")


def _run_local(fn, jobs, workers, on_done) -> list[dict[str, Any]]:
    results: list[dict[str, Any] | None] = [None] * len(jobs)
    # spawn, not fork: TensorFlow's threads do not survive a fork.
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=get_context("spawn")) as pool:
        futures = {pool.submit(_guarded, fn, job): i for i, job in enumerate(jobs)}
        for future in as_completed(futures):
            i = futures[future]
            try:
                results[i] = future.result()
            except Exception as e:  # the worker process itself died
                results[i] = {"ok": False, "error": f"worker died: {type(e).__name__}: {e}"}
            if on_done is not None:
                on_done(i, results[i])
    return results  # type: ignore[return-value]


def _run_ray(fn, jobs, address, on_done) -> list[dict[str, Any]]:
    try:
        import ray
    except ImportError:
        raise ValueError(
            "--backend ray needs Ray: pip install -e \".[ray]\" (or pip install 'ray>=2.9')"
        ) from None
    if address:
        check_ray_address(address)
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_guarded)
        refs = [remote.remote(fn, job) for job in jobs]
        index = {ref: i for i, ref in enumerate(refs)}
        results: list[dict[str, Any] | None] = [None] * len(jobs)
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            i = index[done[0]]
            try:
                results[i] = ray.get(done[0])
            except Exception as e:  # the task's worker died
                results[i] = {"ok": False, "error": f"ray task failed: {type(e).__name__}: {e}"}
            if on_done is not None:
                on_done(i, results[i])
        return results  # type: ignore[return-value]
    finally:
        if started:
            ray.shutdown()


# ---- the summary of a sweep -----------------------------------------------------------------------------


def summarise(runs: list[dict[str, Any]], points: list[dict[str, str]]) -> dict[str, Any]:
    """Per-run rows and, per grid point, the aggregate of the final evaluation means of its runs that worked.

    `runs[i]` carries "seed", "point" (the grid point's dict) and the run's result or its "error".
    """
    rows = [
        {
            "seed": r["seed"],
            **({"point": r["point"]} if r["point"] else {}),
            "ok": r["ok"],
            **(
                {k: r[k] for k in ("mean_return", "std_return", "num_timesteps", "train_seconds", "out")}
                if r["ok"]
                else {"error": r["error"]}
            ),
        }
        for r in runs
    ]
    per_point = []
    for point in points:
        means = [r["mean_return"] for r in rows if r["ok"] and r.get("point", {}) == point]
        per_point.append(
            {"point": point, "name": point_name(point), "aggregate": aggregate(means) if means else None}
        )
    summary: dict[str, Any] = {"seeds": rows}
    if points == [{}]:
        summary["aggregate"] = per_point[0]["aggregate"]
    else:
        summary["aggregate"] = {p["name"]: p["aggregate"] for p in per_point}
        summary["points"] = per_point
    return summary


def table(summary: dict[str, Any]) -> str:
    """The aggregate as a text table, one line per grid point."""
    aggregates = summary["aggregate"]
    if not isinstance(aggregates, dict) or "mean" in aggregates or aggregates is None:
        aggregates = {"": aggregates}
    lines = [f"{'grid point':<32} {'runs':>4} {'mean':>9} {'median':>9} {'IQM':>9}   95% CI of IQM"]
    for name, agg in aggregates.items():
        if agg is None:
            lines.append(f"{name or '(all seeds)':<32} {0:>4}   every run failed")
            continue
        lines.append(
            f"{name or '(all seeds)':<32} {agg['n']:>4} {agg['mean']:>9.2f} {agg['median']:>9.2f} "
            f"{agg['iqm']:>9.2f}   [{agg['ci95_low']:.2f}, {agg['ci95_high']:.2f}]"
        )
    return "\n".join(lines)


# ---- many runs of train.py ------------------------------------------------------------------------------


def run_sweep(
    agent: str,
    env: str,
    *,
    seeds: list[int],
    grid: list[str],
    backend: str = "local",
    workers: int | None = None,
    ray_address: str | None = None,
    out: str | os.PathLike | None = None,
    sets: list[str] | None = None,
    verbose: bool = True,
    **options: Any,
) -> dict[str, Any]:
    """Every seed (times every grid point) as an ordinary run of its own, then summary.json and a figure.

    Runs go to OUT/seed_<s>/ or OUT/<key>=<value>/seed_<s>/; each is trained exactly as `run_one` with that
    seed would train it. A run that fails is reported with its seed and error; the others finish.
    """
    runs_mod.check_env_id(env)
    points = parse_grid(grid)
    sets = list(sets or [])
    for point in points:  # refuse a bad grid value now, not in one worker after the others have run
        runs_mod.typed(agent, runs_mod.split_sets([*sets, *(f"{k}={v}" for k, v in point.items())])[0])
    if workers is not None:
        runs_mod.positive_count("--workers", workers)
    out = Path(out) if out is not None else runs_mod.default_out(env, agent, "sweep")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise runs_mod.UsageError(f"{out} already exists and is not empty: choose a new --out")
    jobs, runs = [], []
    for point in points:
        home = out / point_name(point) if point else out
        for seed in seeds:
            extra = [f"{k}={v}" for k, v in point.items()]
            job = dict(agent=agent, env=env, seed=seed, out=str(home / f"seed_{seed}"), sets=[*sets, *extra])
            jobs.append({**job, **options, "progress": False, "verbose": False})
            runs.append({"seed": seed, "point": point})

    def on_done(i: int, result: dict[str, Any]) -> None:
        what = f"seed {runs[i]['seed']}" + (f" {point_name(runs[i]['point'])}" if runs[i]["point"] else "")
        said = f"mean return {result['mean_return']:.2f}" if result["ok"] else f"FAILED: {result['error']}"
        print(f"[{sum(r.get('ok') is not None for r in runs)}/{len(runs)}] {what}: {said}", file=sys.stderr)

    def record(i: int, result: dict[str, Any]) -> None:
        runs[i].update(result)
        on_done(i, result)

    out.mkdir(parents=True, exist_ok=True)
    run_many(runs_mod.run_one, jobs, backend, workers, ray_address, on_done=record)
    summary = {**summarise(runs, points), "out": str(out), "backend": backend}
    summary["failed"] = sum(not r["ok"] for r in runs)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    groups = {
        point_name(p): [Path(r["out"]) / "metrics.csv" for r in runs if r["ok"] and r["point"] == p]
        for p in points
    }
    plots.sweep_curves(groups, out / "learning_curves.png", title=f"{agent} on {env}, {len(seeds)} seeds")
    if verbose:
        print(table(summary))
        print(f"summary: {out / 'summary.json'}")
    return summary

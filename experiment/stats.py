"""The evaluation protocol's statistics (docs/evaluation.md): count solved, median, IQM with a bootstrap CI.

The interquartile mean and its percentile-bootstrap confidence interval follow Agarwal et al. (2021), "Deep RL
at the edge of the statistical precipice" (rliable): IQM = scipy.stats.trim_mean(x, 0.25). Pure numpy, so the
benchmarks, the sweeps and the tests share one definition.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np


def iqm(values: Sequence[float]) -> float:
    """Interquartile mean: the mean once int(n/4) values are dropped from each end (trim_mean(x, 0.25)).

    A NaN gives NaN, as in scipy: sorted last, it would otherwise be trimmed away unseen."""
    x = np.sort(np.asarray(values, dtype=np.float64))
    if len(x) == 0:
        raise ValueError("iqm of no values")
    if np.isnan(x).any():
        return float("nan")
    k = int(0.25 * len(x))
    return float(x[k : len(x) - k].mean())


def bootstrap_ci(
    values: Sequence[float],
    statistic: Callable[[np.ndarray], float] = iqm,
    n_resamples: int = 2000,
    seed: int = 0,
    confidence: float = 0.95,
) -> tuple[float, float]:
    """Percentile bootstrap interval of `statistic` over runs; seeded, so a summary is repeatable.

    The values are sorted first, so the interval depends on the runs, not on the order they finished in."""
    x = np.sort(np.asarray(values, dtype=np.float64))
    if len(x) == 0:
        raise ValueError("bootstrap_ci of no values")
    if len(x) == 1:
        return float(x[0]), float(x[0])
    rng = np.random.default_rng(seed)
    samples = x[rng.integers(len(x), size=(n_resamples, len(x)))]
    stats = np.array([statistic(s) for s in samples])
    tail = 50.0 * (1.0 - confidence)
    low, high = np.percentile(stats, [tail, 100.0 - tail])
    return float(low), float(high)


def aggregate(values: Sequence[float]) -> dict[str, float]:
    """n, mean, median, IQM with its 95% bootstrap interval, min and max of one number per run."""
    x = np.asarray(values, dtype=np.float64)
    if len(x) == 0:
        raise ValueError("aggregate of no values")
    low, high = bootstrap_ci(x)
    return {
        "n": len(x),
        "mean": float(x.mean()),
        "median": float(np.median(x)),
        "iqm": iqm(x),
        "ci95_low": low,
        "ci95_high": high,
        "min": float(x.min()),
        "max": float(x.max()),
    }


def protocol_report(
    values: Sequence[float], seeds: Sequence[int], solved: Sequence[bool] | None = None
) -> dict[str, Any]:
    """What docs/evaluation.md asks of every reported figure: the aggregate, the count solved, the seeds."""
    if len(values) != len(seeds) or (solved is not None and len(solved) != len(seeds)):
        raise ValueError("one value (and one solved flag) per seed")
    out: dict[str, Any] = {**aggregate(values), "seeds": describe_seeds(seeds)}
    if solved is not None:
        out["solved"] = int(sum(bool(s) for s in solved))
    return out


def describe_seeds(seeds: Sequence[int]) -> str:
    """[1000, 1001, 1002, 1005] -> "1000-1002,1005": the seeds a figure was measured on, in short."""
    parts: list[str] = []
    ordered = sorted(int(s) for s in seeds)
    i = 0
    while i < len(ordered):
        j = i
        while j + 1 < len(ordered) and ordered[j + 1] == ordered[j] + 1:
            j += 1
        parts.append(str(ordered[i]) if i == j else f"{ordered[i]}-{ordered[j]}")
        i = j + 1
    return ",".join(parts)


def format_report(report: dict[str, Any], digits: int = 1) -> str:
    """One line: solved k/n, median, IQM [95% CI], min-max, seeds."""
    f = f"{{:,.{digits}f}}".format
    solved = f"solved {report['solved']}/{report['n']}, " if "solved" in report else ""
    return (
        f"{solved}median {f(report['median'])}, IQM {f(report['iqm'])} "
        f"[{f(report['ci95_low'])}, {f(report['ci95_high'])}], min-max {f(report['min'])}-{f(report['max'])} "
        f"(seeds {report['seeds']})"
    )

"""Figures of runs: a run's learning curve from metrics.csv, and a sweep's mean curve with its 95% band.

matplotlib's object API with the Agg canvas (no pyplot), so drawing never needs a display or touches
global state.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from agents import saving
from experiment.stats import bootstrap_ci


def read_metrics(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """metrics.csv as arrays: (train: step, return; eval: step, mean, std)."""
    train: dict[str, list[float]] = {"step": [], "return": []}
    evals: dict[str, list[float]] = {"step": [], "mean": [], "std": []}
    with Path(path).open(newline="") as f:
        for row in csv.DictReader(f):
            if row["kind"] == "train":
                train["step"].append(float(row["step"]))
                train["return"].append(float(row["return"]))
            elif row["kind"] == "eval":
                evals["step"].append(float(row["step"]))
                evals["mean"].append(float(row["eval_mean"]))
                evals["std"].append(float(row["eval_std"]))
    as_arrays = lambda d: {k: np.asarray(v) for k, v in d.items()}  # noqa: E731
    return as_arrays(train), as_arrays(evals)


def running_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last `window` values at each point (fewer at the start)."""
    cumsum = np.concatenate([[0.0], np.cumsum(x, dtype=np.float64)])
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(idx - window, 0)
    return (cumsum[idx] - cumsum[lo]) / (idx - lo)


def learning_curve(
    metrics_csv: str | os.PathLike,
    out: str | os.PathLike,
    *,
    title: str = "",
    threshold: float | None = None,
    window: int = 100,
) -> Path:
    """Training returns over env steps, their running mean, evaluations with their spread, the goal line."""
    train, evals = read_metrics(metrics_csv)
    fig = Figure(figsize=(8, 4.5), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    if len(train["step"]):
        ax.plot(
            train["step"], train["return"], ".", ms=2, alpha=0.3, color="tab:blue", label="episode return"
        )
        w = max(1, min(window, len(train["return"]) // 5 or 1))
        ax.plot(
            train["step"],
            running_mean(train["return"], w),
            color="tab:blue",
            lw=2,
            label=f"running mean ({w} episodes)",
        )
    if len(evals["step"]):
        ax.errorbar(
            evals["step"],
            evals["mean"],
            yerr=evals["std"],
            fmt="o",
            color="tab:orange",
            capsize=3,
            label="greedy evaluation (mean ± std)",
        )
    if threshold is not None:
        ax.axhline(threshold, ls="--", color="tab:green", lw=1, label=f"solved ({threshold:g})")
    return _save_curves(fig, ax, out, "return", title)


def seed_curves(curves: list[dict[str, np.ndarray]], n_marks: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """Each run's running-mean return (20 episodes) read off at common step marks, to the longest run's end.

    Runs whose episodes end at different steps can then be averaged. A run that stopped sooner (solved,
    with stop-when-solved on) keeps its last value from there on: it is the policy the run ended with.
    Ending at the first run to stop would cut every curve where the quickest seed solved.
    """
    start, end = min(c["step"][0] for c in curves), max(c["step"][-1] for c in curves)
    marks = np.linspace(start, end, n_marks)
    ys = np.array([np.interp(marks, c["step"], running_mean(c["return"], 20)) for c in curves])
    return marks, ys


def sweep_curves(groups: dict[str, list[Path]], out: str | os.PathLike, *, title: str = "") -> Path:
    """Mean training curve over seeds with a bootstrap 95% band, one colour per grid point (`seed_curves`)."""
    fig = Figure(figsize=(8, 4.5), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for i, (name, paths) in enumerate(groups.items()):
        curves = [read_metrics(p)[0] for p in paths]
        curves = [c for c in curves if len(c["step"]) > 1]
        if not curves:
            continue
        marks, ys = seed_curves(curves)
        band = np.array([bootstrap_ci(col, np.mean, n_resamples=500) for col in ys.T])
        colour = f"C{i % 10}"
        label = f"{name or 'all seeds'} ({len(curves)} seeds)"
        ax.plot(marks, ys.mean(axis=0), color=colour, lw=2, label=label)
        ax.fill_between(marks, band[:, 0], band[:, 1], color=colour, alpha=0.2)
    return _save_curves(
        fig, ax, out, "return (running mean of 20 episodes)", title or "mean over seeds, 95% band"
    )


def _save_curves(fig: Figure, ax: Any, out: str | os.PathLike, ylabel: str, title: str) -> Path:
    """Axes labels, grid and legend of a returns-over-steps figure, then the PNG."""
    ax.set_xlabel("env steps")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize=8, framealpha=0.9)
    fig.tight_layout()
    return save_figure(fig, out)


def save_figure(fig: Figure, out: str | os.PathLike) -> Path:
    """The figure's file whole or not at all (a kill mid-write keeps the old one); format from the suffix,
    and a name without one gets ".png", as matplotlib's own savefig gives it."""
    out = Path(out) if Path(out).suffix else Path(f"{out}.png")
    buffer = io.BytesIO()
    fig.savefig(buffer, format=out.suffix.lstrip(".").lower())
    saving.atomic_write(out, buffer.getvalue())
    return out

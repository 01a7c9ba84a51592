"""Figures of a run: the learning curve from metrics.csv and, for RobotMaze, the greedy policy on the map.

matplotlib's object API with the Agg canvas (no pyplot), so drawing never needs a display or touches
global state.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib import patheffects
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

if TYPE_CHECKING:
    from agents.base import Agent

ARROWS = {0: (0.0, 0.32), 1: (0.32, 0.0), 2: (0.0, -0.32), 3: (-0.32, 0.0)}
"""(dx, dy) of the arrow for each RobotMaze action, in plot units (y points up: row 0 is drawn on top)."""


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


def state_values(agent: Agent, states: np.ndarray) -> np.ndarray:
    """The agent's estimate of V(s) for a batch of states, from whatever it learns.

    Tried in turn: a Q-table (max over actions), a V-table, a critic network, a Q-network (max over actions).
    """
    states = np.asarray(states, np.int64) - getattr(agent.observation_space, "start", 0)
    q_table = getattr(agent, "q_table", None)
    if q_table is not None:
        return np.asarray(q_table)[states].max(axis=1)
    values = getattr(agent, "values", None)
    if isinstance(values, np.ndarray):
        return values[states]
    raw = np.asarray(states) + getattr(agent.observation_space, "start", 0)
    critic = getattr(agent, "critic", None)
    if critic is not None:
        return np.asarray(critic(raw, training=False), np.float64).reshape(len(raw))
    q_network = getattr(agent, "q_network", None)
    if q_network is not None:
        return np.asarray(q_network(raw, training=False), np.float64).max(axis=1)
    raise ValueError(
        f"{type(agent).__name__} has no q_table, values, critic or q_network to read values from"
    )


def _maze_states(agent: Agent, maze: Any) -> tuple[list[tuple[int, int]], np.ndarray]:
    """The free cells and, for each, the state to show it in.

    Cells on the greedy route from the start (its most likely outcome at each step) are shown in the state
    the route passes them in, so the route reads as the agent walks it; every other cell with all powers
    still present (a power cell just after its own power is collected, as the robot stands on it then).
    """
    on_route: dict[int, int] = {}
    s, seen = maze.start_state, set()
    while s not in seen:
        seen.add(s)
        on_route.setdefault(s % maze.n_cells, s)
        _, s, _, terminated = max(maze.P[s][int(agent.predict(s))], key=lambda outcome: outcome[0])
        if terminated:
            break
    cells, states = [], []
    for r, line in enumerate(maze.desc):
        for c, ch in enumerate(line):
            if ch in "#GM":
                continue
            cell = r * maze.ncol + c
            mask = maze.full_mask
            if ch == "P":
                mask &= ~(1 << maze.powers.index((r, c)))
            cells.append((r, c))
            states.append(on_route.get(cell, mask * maze.n_cells + cell))
    return cells, np.asarray(states, np.int64)


def policy_map(agent: Agent, env: Any, out: str | os.PathLike, *, title: str = "") -> Path:
    """RobotMaze's map, each free cell coloured by the agent's state value, its greedy action an arrow."""
    maze = env.unwrapped
    cells, states = _maze_states(agent, maze)
    values = state_values(agent, states)
    actions = np.asarray(agent.predict(states, deterministic=True)).reshape(-1)
    nrow, ncol = maze.nrow, maze.ncol
    grid = np.full((nrow, ncol), np.nan)
    for (r, c), v in zip(cells, values, strict=True):
        grid[r, c] = v

    fig = Figure(figsize=(1.0 + 0.75 * ncol, 0.6 + 0.75 * nrow), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    extent = (-0.5, ncol - 0.5, nrow - 0.5, -0.5)
    image = ax.imshow(np.ma.masked_invalid(grid), cmap="viridis", extent=extent, interpolation="nearest")
    fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04, label="state value")
    special = {"#": ("#3c3c46", ""), "G": ("#3cbe5a", "G"), "M": ("#d73232", "M")}
    for r, line in enumerate(maze.desc):
        for c, ch in enumerate(line):
            if ch in special:
                colour, label = special[ch]
                ax.add_patch(_square(r, c, colour))
                if label:
                    ax.text(c, r, label, ha="center", va="center", color="white", fontsize=14, weight="bold")
            elif ch in "SP":
                ax.text(
                    c - 0.42,
                    r - 0.42,
                    ch,
                    ha="left",
                    va="top",
                    fontsize=9,
                    weight="bold",
                    color="gold" if ch == "P" else "white",
                    path_effects=[patheffects.withStroke(linewidth=2, foreground="black")],
                )
    undecided = _undecided(agent, states)
    for (r, c), a, v, blank in zip(cells, actions, values, undecided, strict=True):
        colour = "k" if image.norm(v) > 0.6 else "w"  # dark text on the bright end of viridis
        ax.text(c + 0.44, r + 0.44, str(round(float(v))), ha="right", va="bottom", fontsize=7, color=colour)
        if blank:  # an untouched table row: no action is preferred, so none is drawn
            ax.plot(c, r, "o", ms=3, color="white")
            continue
        dx, dy = ARROWS[int(a)]
        ax.arrow(
            c - dx / 2,
            r + dy / 2,
            dx,
            -dy,
            width=0.04,
            head_width=0.2,
            head_length=0.14,
            length_includes_head=True,
            color="white",
            ec="black",
            lw=0.5,
        )
    ax.set_xticks(range(ncol))
    ax.set_yticks(range(nrow))
    ax.set_xlim(-0.5, ncol - 0.5)
    ax.set_ylim(nrow - 0.5, -0.5)
    ax.set_title(title or f"{type(agent).__name__}: greedy action and state value", fontsize=10)
    fig.tight_layout()
    fig.savefig(out)
    return Path(out)


def _undecided(agent: Agent, states: np.ndarray) -> np.ndarray:
    """States whose table row is all equal (never updated), for the tabular agents; none otherwise."""
    table = getattr(agent, "q_table", getattr(agent, "preferences", None))
    if not isinstance(table, np.ndarray):
        return np.zeros(len(states), bool)
    rows = table[np.asarray(states) - getattr(agent.observation_space, "start", 0)]
    return np.all(rows == rows[:, :1], axis=1)


def _square(r: int, c: int, colour: str) -> Any:
    from matplotlib.patches import Rectangle

    return Rectangle((c - 0.5, r - 0.5), 1, 1, facecolor=colour, edgecolor="none")


def play(agent: Agent, env: Any, seed: int | None, on_frame: Any) -> tuple[float, int]:
    """One greedy episode, `on_frame(env.render())` after the reset and after every step; (return, length)."""
    obs, _ = env.reset(seed=seed)
    on_frame(env.render())
    total, length, done = 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(agent.predict(obs, deterministic=True))
        total, length = total + float(reward), length + 1
        on_frame(env.render())
        done = terminated or truncated
    return total, length


def episode_gif(agent: Agent, env: Any, out: str | os.PathLike, *, seed: int | None = None) -> int:
    """One greedy episode as an animated GIF; `env` must render "rgb_array". Returns the frame count."""
    from PIL import Image

    if env.render_mode != "rgb_array":
        raise ValueError(
            f"episode_gif needs an env made with render_mode='rgb_array', not {env.render_mode!r}"
        )
    frames: list[Any] = []
    play(agent, env, seed, frames.append)
    fps = env.metadata.get("render_fps") or 30
    images = [Image.fromarray(np.asarray(frame, np.uint8)) for frame in frames]
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    images[0].save(out, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return len(images)


def sweep_curves(groups: dict[str, list[Path]], out: str | os.PathLike, *, title: str = "") -> Path:
    """Mean training curve over seeds with a bootstrap 95% band, one colour per grid point.

    Each run's running-mean return is read off at common step marks, so runs whose episodes end at
    different steps can be averaged.
    """
    from experiment.stats import bootstrap_ci

    fig = Figure(figsize=(8, 4.5), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for i, (name, paths) in enumerate(groups.items()):
        curves = [read_metrics(p)[0] for p in paths]
        curves = [c for c in curves if len(c["step"]) > 1]
        if not curves:
            continue
        end = min(c["step"][-1] for c in curves)
        marks = np.linspace(min(c["step"][0] for c in curves), end, 60)
        ys = np.array([np.interp(marks, c["step"], running_mean(c["return"], 20)) for c in curves])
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
    fig.savefig(out)
    return Path(out)

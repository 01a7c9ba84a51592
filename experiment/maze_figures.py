"""RobotMaze's policy map: the greedy action and the state value of every cell, drawn on the map."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib import patheffects
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from experiment.figures import save_figure

if TYPE_CHECKING:
    from agents.base import Agent

ARROWS = {0: (0.0, 0.32), 1: (0.32, 0.0), 2: (0.0, -0.32), 3: (-0.32, 0.0)}
"""(dx, dy) of the arrow for each RobotMaze action, in plot units (y points up: row 0 is drawn on top)."""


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
    shown = np.ma.masked_where(~(np.abs(grid) <= 1e30), grid)  # NaN, and values no colour bar can span
    image = ax.imshow(shown, cmap="viridis", extent=extent, interpolation="nearest")  # (initial_value=1e308)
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
    return save_figure(fig, out)


def _undecided(agent: Agent, states: np.ndarray) -> np.ndarray:
    """States whose table row is all equal (never updated), for the tabular agents; none otherwise."""
    table = getattr(agent, "q_table", getattr(agent, "preferences", None))
    if not isinstance(table, np.ndarray):
        return np.zeros(len(states), bool)
    rows = table[np.asarray(states) - getattr(agent.observation_space, "start", 0)]
    return np.all(rows == rows[:, :1], axis=1)


def _square(r: int, c: int, colour: str) -> Any:
    return Rectangle((c - 0.5, r - 0.5), 1, 1, facecolor=colour, edgecolor="none")

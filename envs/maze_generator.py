"""A seeded family of solvable robot mazes: `random_map(size, seed) -> list[str]` for RobotMazeEnv's `desc`.

Built so that a map is worth learning on, not just valid: the goal sits far from the start, mines are put
beside (and sometimes on) a shortest route, so the short way is the risky way, and powers are put near the
route, where a detour through them sometimes pays. Every draw comes from one `numpy.random.Generator`
seeded by `seed`, so a (size, seed, parameters) tuple is one map on every machine; every map returned has
passed `validate_map`.
"""

from __future__ import annotations

import numbers
from collections import deque
from typing import Any

import numpy as np

from envs.maps import MAX_POWERS, MOVES, validate_map

MAX_SIDE = 32
"""Largest side the generator builds (the family studied in bench/tabular_study.py is up to 10x10)."""
ATTEMPTS = 200
"""Fresh wall layouts tried before the parameters are declared impossible."""

Cell = tuple[int, int]


def random_map(
    size: Any,
    seed: Any,
    n_mines: int | None = None,
    n_powers: int | None = None,
    wall_fraction: float = 0.2,
) -> list[str]:
    """A solvable map of `size` (an int for a square, or (rows, cols)), deterministic per `seed`.

    `n_mines`: None draws 1 to 1 + cells // 16 of them; `n_powers`: None draws 0 to 3 (at most 10;
    fewer on maps too small for them);
    `wall_fraction`: the share of cells drawn as walls (in [0, 0.5]). Bad parameters raise ValueError
    naming them; so does a request that cannot fit (e.g. more mines than free cells).
    """
    nrow, ncol = _check_size(size)
    seed = _check_int("seed", seed, low=0)
    if isinstance(wall_fraction, bool) or not isinstance(wall_fraction, numbers.Real):
        raise ValueError(f"wall_fraction must be a number in [0, 0.5], got {wall_fraction!r}")
    if not 0.0 <= wall_fraction <= 0.5:
        raise ValueError(f"wall_fraction must be in [0, 0.5], got {wall_fraction!r}")
    rng = np.random.default_rng(seed)
    cells = nrow * ncol
    if n_powers is None:  # defaults leave room for a start, a goal, a mine and a free cell
        n_powers = int(rng.integers(0, max(0, min(3, cells - 4)) + 1))
    n_powers = _check_int("n_powers", n_powers, low=0, high=MAX_POWERS)
    if n_mines is None:
        n_mines = int(rng.integers(0, 1 + cells // 16)) + 1
        n_mines = max(0, min(n_mines, cells - 3 - n_powers))
    n_mines = _check_int("n_mines", n_mines, low=0)
    if n_mines + n_powers + 2 > cells:
        raise ValueError(
            f"n_mines={n_mines} and n_powers={n_powers} do not fit a {nrow}x{ncol} map "
            "with a start and a goal"
        )
    for _ in range(ATTEMPTS):
        grid = _attempt(rng, nrow, ncol, n_mines, n_powers, float(wall_fraction))
        if grid is not None:
            return validate_map(["".join(row) for row in grid])
    raise ValueError(
        f"no solvable {nrow}x{ncol} map with n_mines={n_mines}, n_powers={n_powers} and "
        f"wall_fraction={wall_fraction} in {ATTEMPTS} attempts: ask for fewer mines or walls"
    )


def _attempt(
    rng: np.random.Generator, nrow: int, ncol: int, n_mines: int, n_powers: int, wall_fraction: float
) -> list[list[str]] | None:
    """One draw: walls, then start and a far goal, then mines near the route, then powers; None if stuck."""
    grid = [["#" if rng.random() < wall_fraction else "." for _ in range(ncol)] for _ in range(nrow)]
    free = [(r, c) for r in range(nrow) for c in range(ncol) if grid[r][c] == "."]
    if len(free) < n_mines + n_powers + 2:
        return None
    start = free[int(rng.integers(len(free)))]
    dist = _distances(grid, start)
    others = [cell for cell in dist if cell != start]
    if len(others) < n_mines + n_powers + 1:
        return None
    far = max(dist.values())
    goals = [cell for cell in others if dist[cell] >= 0.6 * far]  # the far part of start's region
    goal = goals[int(rng.integers(len(goals)))]
    grid[start[0]][start[1]], grid[goal[0]][goal[1]] = "S", "G"
    route = _route(grid, start, goal, rng)
    for _ in range(n_mines):
        if not _place_mine(grid, rng, route, start, goal):
            return None
    route = _route(grid, start, goal, rng)  # the shortest safe route once the mines are down
    near = _near(grid, route, 2)
    for _ in range(n_powers):
        pool = near if near and rng.random() < 0.7 else _cells(grid, ".")
        if not pool:
            return None
        r, c = pool.pop(int(rng.integers(len(pool))))
        grid[r][c] = "P"
        near = [cell for cell in near if grid[cell[0]][cell[1]] == "."]
    return grid


def _place_mine(
    grid: list[list[str]], rng: np.random.Generator, route: list[Cell], start: Cell, goal: Cell
) -> bool:
    """A mine beside the route (70%), on it (15%, if the goal stays reachable) or anywhere free."""
    u = rng.random()
    pool = _near(grid, route, 1) if u < 0.70 else route[1:-1] if u < 0.85 else _cells(grid, ".")
    pool = [cell for cell in pool if grid[cell[0]][cell[1]] == "."]
    order = rng.permutation(len(pool))
    for i in order:
        r, c = pool[int(i)]
        grid[r][c] = "M"
        if goal in _distances(grid, start):
            return True
        grid[r][c] = "."
    free = _cells(grid, ".")
    for i in rng.permutation(len(free)):  # the preferred spots all cut the goal off: anywhere else
        r, c = free[int(i)]
        grid[r][c] = "M"
        if goal in _distances(grid, start):
            return True
        grid[r][c] = "."
    return False


def _distances(grid: list[list[str]], start: Cell) -> dict[Cell, int]:
    """BFS steps from `start` to every cell reachable without crossing a wall or a mine (goals end a path)."""
    nrow, ncol = len(grid), len(grid[0])
    dist, todo = {start: 0}, deque([start])
    while todo:
        r, c = todo.popleft()
        if grid[r][c] == "G" and (r, c) != start:
            continue
        for dr, dc in MOVES:
            nr, nc = r + dr, c + dc
            if 0 <= nr < nrow and 0 <= nc < ncol and (nr, nc) not in dist and grid[nr][nc] not in "#M":
                dist[nr, nc] = dist[r, c] + 1
                todo.append((nr, nc))
    return dist


def _route(grid: list[list[str]], start: Cell, goal: Cell, rng: np.random.Generator) -> list[Cell]:
    """One shortest safe route start -> goal, walked back from the goal with ties broken at random."""
    dist = _distances(grid, start)
    path = [goal]
    while path[-1] != start:
        r, c = path[-1]
        back = [(r + dr, c + dc) for dr, dc in MOVES if dist.get((r + dr, c + dc)) == dist[r, c] - 1]
        path.append(back[int(rng.integers(len(back)))])
    return path[::-1]


def _near(grid: list[list[str]], route: list[Cell], radius: int) -> list[Cell]:
    """Free cells off the route within `radius` steps (Manhattan) of it, in row-major order."""
    on_route = set(route)
    return [
        (r, c)
        for r, c in _cells(grid, ".")
        if (r, c) not in on_route and min(abs(r - a) + abs(c - b) for a, b in route) <= radius
    ]


def _cells(grid: list[list[str]], ch: str) -> list[Cell]:
    return [(r, c) for r, row in enumerate(grid) for c, x in enumerate(row) if x == ch]


def _check_int(name: str, value: Any, low: int, high: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < low or (high is not None and value > high):
        bounds = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ValueError(f"{name} must be {bounds}, got {value}")
    return int(value)


def _check_size(size: Any) -> tuple[int, int]:
    """An int n (n x n) or a pair (rows, cols), each side in [1, MAX_SIDE] with at least 2 cells."""
    if isinstance(size, (list, tuple)) and len(size) == 2:
        nrow, ncol = (_check_int("size", side, low=1, high=MAX_SIDE) for side in size)
    elif isinstance(size, (list, tuple)):
        raise ValueError(f"size must be an int or a pair (rows, cols), got {size!r}")
    else:
        nrow = ncol = _check_int("size", size, low=1, high=MAX_SIDE)
    if nrow * ncol < 2:
        raise ValueError(f"size {nrow}x{ncol} has no room for a start and a goal")
    return nrow, ncol

"""RobotMaze maps: the cell alphabet, the moves, the default map and the validation every map passes.

Apart from the env so that the map generator (envs.maze_generator) and the env both build on it without
importing each other.
"""

from __future__ import annotations

from collections import deque
from typing import Any

UP, RIGHT, DOWN, LEFT = 0, 1, 2, 3
MOVES = ((-1, 0), (0, 1), (1, 0), (0, -1))  # (d_row, d_col) per action
ACTION_NAMES = ("Up", "Right", "Down", "Left")
CELL_CHARS = "SGMP.#"
MAX_POWERS = 10
REWARD_GOAL, REWARD_MINE, REWARD_POWER, REWARD_STEP = 100.0, -100.0, 1.0, -1.0

# The shortest route (12 steps, return 89) runs down column 0 and along the bottom row beside the
# mines. The optimum at slip=0 (14 steps, return 93) takes the top row and the right-hand column,
# collecting all three powers for two extra steps; it is also the route with no mine next to it.
DEFAULT_MAP = [
    "S..P...",
    ".#####.",
    ".#...P.",
    ".M.M#.#",
    "...#..P",
    ".M.M.#.",
    "......G",
]


def validate_map(desc: Any) -> list[str]:
    """Return `desc` as a list of str, or raise ValueError naming what is wrong with it."""
    if isinstance(desc, (str, bytes)) or not isinstance(desc, (list, tuple)):
        raise ValueError(f"map must be a list of strings, got {type(desc).__name__}")
    if not all(isinstance(row, str) for row in desc):
        raise ValueError("map must be a list of strings: every row must be a str")
    rows = list(desc)
    if not any(rows):  # no cell at all; a first row empty beside others is ragged, said below
        raise ValueError("map is empty: it needs at least one row and one column")
    for r, row in enumerate(rows):
        for c, ch in enumerate(row):
            if ch not in CELL_CHARS:
                raise ValueError(
                    f"unknown character {ch!r} in map at row {r}, col {c} (allowed: S G M P . #)"
                )
    for r, row in enumerate(rows):
        if len(row) != len(rows[0]):
            raise ValueError(
                f"ragged map: row {r} has length {len(row)} but row 0 has {len(rows[0])}; "
                "all rows must have equal length"
            )
    cells = "".join(rows)
    n_start = cells.count("S")
    if n_start != 1:
        what = "no start cell 'S'" if n_start == 0 else f"several start cells 'S' ({n_start})"
        raise ValueError(f"map has {what}; it needs exactly one start")
    if "G" not in cells:
        raise ValueError("map has no goal cell 'G'; it needs at least one goal")
    nrow, ncol = len(rows), len(rows[0])
    start = divmod(cells.index("S"), ncol)
    seen, todo = {start}, deque([start])
    while todo:  # BFS over cells the robot can stand on without dying
        r, c = todo.popleft()
        if rows[r][c] == "G":
            break
        for dr, dc in MOVES:
            nr, nc = r + dr, c + dc
            if 0 <= nr < nrow and 0 <= nc < ncol and (nr, nc) not in seen and rows[nr][nc] not in "#M":
                seen.add((nr, nc))
                todo.append((nr, nc))
    else:
        blockers = "walls '#' and mines 'M'" if "M" in cells else "walls '#'"
        raise ValueError(f"no goal 'G' is reachable from the start 'S': {blockers} cut it off")
    n_powers = cells.count("P")
    if n_powers > MAX_POWERS:
        raise ValueError(f"map has {n_powers} power cells 'P'; at most {MAX_POWERS} powers are allowed")
    return rows

"""RobotMaze: an exact, tabular grid world with walls, mines, one-shot power cells and optional slip."""

from __future__ import annotations

import bisect
import itertools
import numbers
import sys
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import colorize

from envs.maps import (  # noqa: F401 - re-exported: the map's alphabet and rules belong to the env's API
    ACTION_NAMES,
    CELL_CHARS,
    DEFAULT_MAP,
    DOWN,
    LEFT,
    MAX_POWERS,
    MOVES,
    REWARD_GOAL,
    REWARD_MINE,
    REWARD_POWER,
    REWARD_STEP,
    RIGHT,
    UP,
    validate_map,
)
from envs.maze_generator import random_map as generate_map

CELL_SIZE = 32  # pixels per cell in rgb_array frames
COLOURS = {  # tile colours for rgb_array
    "S": (150, 190, 240),
    "G": (60, 190, 90),
    "M": (215, 50, 50),
    "P": (250, 205, 40),
    ".": (235, 235, 235),
    "#": (60, 60, 70),
}
ROBOT_COLOUR = (30, 60, 200)
GRID_COLOUR = (150, 150, 160)


class RobotMazeEnv(gym.Env):
    """A robot crosses a walled grid to a goal, avoiding mines and collecting one-shot power cells.

    ## Description
    The map is a list of equal-length strings. `S` start (exactly one), `G` goal (one or more),
    `M` mine, `P` power, `.` free, `#` wall. The robot starts on `S` with every power present.
    Walking over a power cell collects it (+1 instead of the usual -1) and the cell then counts as
    free, so a detour through two or more powers can pay for itself. The dynamics are fully known:
    `P[s][a]` lists `(prob, next_state, reward, terminated)` exactly as FrozenLake does, and
    `envs.solve` computes the optimal policy from it.

    ## Action Space
    `Discrete(4)`: 0 up, 1 right, 2 down, 3 left. A move into a wall or off the grid leaves the
    robot where it is.

    ## Observation Space
    `Discrete(n_cells * 2**n_powers)`, index `mask * n_cells + row * ncol + col`, where bit i of
    `mask` is set while the i-th `P` (row-major order) is still uncollected. The state is Markov.
    `encode(row, col, mask)` / `decode(state)` convert; `nrow`, `ncol`, `n_cells`, `powers` (the
    (row, col) of bit i), `n_powers`, `full_mask` and `start_state` describe the layout. States on
    goal, mine and wall cells are absorbing: `P[s][a] == [(1.0, s, 0.0, True)]` (wall states are
    never reached; terminal, so value iteration gives them 0 and nothing can loop in them).

    ## Starting State
    The robot on `S` with all powers present: `start_state = full_mask * n_cells + S index`.

    ## Rewards
    By the cell the robot ends the step on: goal +100, mine -100, an uncollected power +1,
    anything else -1 (a bump into a wall or the edge included).

    ## Episode End
    Termination: the robot reaches a goal or a mine. Truncation: 100 steps (`gym.make` TimeLimit).

    ## Information
    `step()` returns `{"prob": p}`, the probability of the sampled outcome; `reset()` `{"prob": 1}`.
    Sampling is FrozenLake's: one `np_random.random()` per step (and one per reset), so a seed
    fixes the whole trajectory.

    ## Arguments
    ```python
    gym.make("RobotMaze-v0", desc=None, slip=0.0, render_mode=None)
    gym.make("RobotMaze-v0", random_map=8, map_seed=1003)   # a generated map (any n_mines, n_powers)
    ```
    * `desc`: the map (list or tuple of str); `None` is `DEFAULT_MAP`. A bad map raises ValueError.
    * `random_map`: instead of `desc`, the size of a map drawn by `envs.random_map`: an int n (n x n)
      or [rows, cols]; with `map_seed` (default 0), `n_mines` and `n_powers` (default None: drawn
      from the seed) passed on to it. Plain JSON values, so train.py's `--set env.random_map=8
      --set env.map_seed=1003` and a save's env kwargs remake the same map.
    * `slip`: with this probability the move goes in one of the two perpendicular directions
      instead (half each). Outcomes are listed in FrozenLake's order (a-1, a, a+1) mod 4.
    * `render_mode`: `None`, `"ansi"` (text, robot shown as `R`) or `"rgb_array"` (numpy image).
      `gym.make(..., render_mode="human")` shows the rgb frames in a pygame window through
      gymnasium's HumanRendering wrapper (needs `pip install pygame`).

    ## Version History
    * v0: Initial version release
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(
        self,
        desc: list[str] | tuple[str, ...] | None = None,
        slip: float = 0.0,
        render_mode: str | None = None,
        random_map: int | list[int] | tuple[int, int] | None = None,
        map_seed: int = 0,
        n_mines: int | None = None,
        n_powers: int | None = None,
    ) -> None:
        # Validate everything before setting attributes, so a failure never leaves a half-built env.
        if random_map is not None:
            if desc is not None:
                raise ValueError("give either desc (a map) or random_map (a size to generate), not both")
            desc = generate_map(random_map, map_seed, n_mines=n_mines, n_powers=n_powers)
        elif n_mines is not None or n_powers is not None or map_seed != 0:
            raise ValueError(
                "map_seed, n_mines and n_powers need random_map (the size of the map to generate)"
            )
        rows = validate_map(DEFAULT_MAP if desc is None else desc)
        if isinstance(slip, bool) or not isinstance(slip, numbers.Real) or not 0.0 <= slip <= 1.0:
            raise ValueError(f"slip must be a probability in [0, 1], got {slip!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            modes = self.metadata["render_modes"]
            hint = ' (for a window: gym.make("RobotMaze-v0", render_mode="human"))' * (render_mode == "human")
            raise ValueError(f"render_mode must be None or one of {modes}, got {render_mode!r}{hint}")
        self.desc: list[str] = rows
        self.slip = float(slip)
        self.render_mode = render_mode
        self.nrow, self.ncol = len(rows), len(rows[0])
        self.n_cells = self.nrow * self.ncol
        cells = "".join(rows)
        self.powers: list[tuple[int, int]] = [divmod(i, self.ncol) for i, ch in enumerate(cells) if ch == "P"]
        self.n_powers = len(self.powers)
        self._power_bit = {rc: 1 << i for i, rc in enumerate(self.powers)}
        self.full_mask = (1 << self.n_powers) - 1
        self.start_state = self.full_mask * self.n_cells + cells.index("S")
        n_states = self.n_cells << self.n_powers
        self.observation_space = spaces.Discrete(n_states)
        self.action_space = spaces.Discrete(4)
        self.initial_state_distrib = np.zeros(n_states)
        self.initial_state_distrib[self.start_state] = 1.0
        self.P: dict[int, dict[int, list[tuple[float, int, float, bool]]]] = {
            s: {a: self._transitions(s, a) for a in range(4)} for s in range(n_states)
        }
        # step() table: per state, per action, (cumulative probabilities, outcomes), built once from P.
        self._table = [
            [(tuple(itertools.accumulate(t[0] for t in self.P[s][a])), tuple(self.P[s][a])) for a in range(4)]
            for s in range(n_states)
        ]
        self.s = self.start_state
        self.lastaction: int | None = None
        self._background: np.ndarray | None = None

    def encode(self, row: int, col: int, mask: int) -> int:
        """State index of the robot at (row, col) with power bitmask `mask` still present."""
        if not (0 <= row < self.nrow and 0 <= col < self.ncol and 0 <= mask <= self.full_mask):
            raise ValueError(
                f"(row={row}, col={col}, mask={mask}) is outside this {self.nrow}x{self.ncol} maze"
            )
        return mask * self.n_cells + row * self.ncol + col

    def decode(self, state: int) -> tuple[int, int, int]:
        """(row, col, mask) of a state index, the inverse of `encode`."""
        if not 0 <= state < self.observation_space.n:
            raise ValueError(f"state {state} is outside [0, {self.observation_space.n})")
        mask, cell = divmod(int(state), self.n_cells)
        return cell // self.ncol, cell % self.ncol, mask

    def _transitions(self, s: int, a: int) -> list[tuple[float, int, float, bool]]:
        """FrozenLake-style outcome list of action `a` in state `s` (zero-probability slips dropped)."""
        row, col, mask = self.decode(s)
        if self.desc[row][col] in "GM#":
            return [(1.0, s, 0.0, True)]
        side = self.slip / 2.0
        outcomes = []
        for b, prob in (((a - 1) % 4, side), (a, 1.0 - self.slip), ((a + 1) % 4, side)):
            if prob <= 0.0:
                continue
            r, c = row + MOVES[b][0], col + MOVES[b][1]
            if not (0 <= r < self.nrow and 0 <= c < self.ncol) or self.desc[r][c] == "#":
                r, c = row, col
            cell, new_mask = self.desc[r][c], mask
            reward, terminated = REWARD_STEP, False
            if cell == "G":
                reward, terminated = REWARD_GOAL, True
            elif cell == "M":
                reward, terminated = REWARD_MINE, True
            elif cell == "P" and mask & self._power_bit[r, c]:
                reward, new_mask = REWARD_POWER, mask & ~self._power_bit[r, c]
            outcomes.append((prob, new_mask * self.n_cells + r * self.ncol + c, reward, terminated))
        return outcomes

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, float]]:
        a = int(action)
        if not 0 <= a < 4:
            raise ValueError(f"action must be 0, 1, 2 or 3, got {action!r}")
        cum, outcomes = self._table[self.s][a]
        # The same single draw as gymnasium's categorical_sample: first index with cumsum > u, else 0.
        i = bisect.bisect_right(cum, self.np_random.random())
        p, s, r, t = outcomes[i if i < len(cum) else 0]
        self.s, self.lastaction = s, a
        return s, r, t, False, {"prob": p}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict]:
        super().reset(seed=seed)
        # One draw, as FrozenLake/CliffWalking's categorical_sample of the start, so seeded streams align.
        self.np_random.random()
        self.s, self.lastaction = self.start_state, None
        return int(self.s), {"prob": 1}

    def render(self) -> str | np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                'You can specify the render_mode at initialization, e.g. gym.make("RobotMaze-v0", '
                'render_mode="rgb_array")'
            )
            return None
        return self._render_text() if self.render_mode == "ansi" else self._render_rgb()

    def _current_grid(self) -> tuple[list[list[str]], int, int]:
        """The map as it is now (collected powers shown as free) and the robot's (row, col)."""
        row, col, mask = self.decode(self.s)
        grid = [list(line) for line in self.desc]
        for i, (r, c) in enumerate(self.powers):
            if not mask >> i & 1:
                grid[r][c] = "."
        return grid, row, col

    def _render_text(self) -> str:
        grid, row, col = self._current_grid()
        grid[row][col] = colorize("R", "red", highlight=True) if sys.stdout.isatty() else "R"
        header = f"  ({ACTION_NAMES[self.lastaction]})\n" if self.lastaction is not None else "\n"
        return header + "\n".join("".join(line) for line in grid) + "\n"

    def _render_rgb(self) -> np.ndarray:
        k = CELL_SIZE
        if self._background is None:  # tiles with every power present, and grid lines
            img = np.empty((self.nrow * k, self.ncol * k, 3), dtype=np.uint8)
            for r, line in enumerate(self.desc):
                for c, ch in enumerate(line):
                    img[r * k : (r + 1) * k, c * k : (c + 1) * k] = COLOURS[ch]
            img[::k, :] = GRID_COLOUR
            img[:, ::k] = GRID_COLOUR
            img[-1, :] = GRID_COLOUR
            img[:, -1] = GRID_COLOUR
            self._background = img
        img = self._background.copy()
        grid, row, col = self._current_grid()
        for r, c in self.powers:
            if grid[r][c] == ".":  # a collected power: the free tile, inside the grid lines and the border
                bottom, right = min((r + 1) * k, len(img) - 1), min((c + 1) * k, img.shape[1] - 1)
                img[r * k + 1 : bottom, c * k + 1 : right] = COLOURS["."]
        yy, xx = np.ogrid[:k, :k]
        disk = (yy - k / 2 + 0.5) ** 2 + (xx - k / 2 + 0.5) ** 2 <= (0.35 * k) ** 2
        img[row * k : (row + 1) * k, col * k : (col + 1) * k][disk] = ROBOT_COLOUR
        return img

"""envs.random_map: seeded, always a valid solvable map, reachable through gym.make; bad parameters named."""

from __future__ import annotations

from collections import deque

import gymnasium as gym
import numpy as np
import pytest

import envs
from envs.maps import MOVES, validate_map


def distances(desc: list[str], source: str) -> dict[tuple[int, int], int]:
    """BFS steps from the cell `source` ("S" or "G") over cells that are neither walls nor mines."""
    cells = "".join(desc)
    ncol = len(desc[0])
    start = divmod(cells.index(source), ncol)
    dist, todo = {start: 0}, deque([start])
    while todo:
        r, c = todo.popleft()
        for dr, dc in MOVES:
            nr, nc = r + dr, c + dc
            if 0 <= nr < len(desc) and 0 <= nc < ncol and (nr, nc) not in dist and desc[nr][nc] not in "#M":
                dist[nr, nc] = dist[r, c] + 1
                todo.append((nr, nc))
    return dist


def safe_distance(desc: list[str]) -> int | None:
    """Steps of the shortest route S -> G that never stands on a mine or a wall; None if there is none."""
    goal = divmod("".join(desc).index("G"), len(desc[0]))
    return distances(desc, "S").get(goal)


def mine_beside_a_shortest_route(desc: list[str]) -> bool:
    from_start, from_goal = distances(desc, "S"), distances(desc, "G")
    length = safe_distance(desc)
    route = [cell for cell, d in from_start.items() if d + from_goal.get(cell, 10**6) == length]
    return any(
        desc[r + dr][c + dc] == "M"
        for r, c in route
        for dr, dc in MOVES
        if 0 <= r + dr < len(desc) and 0 <= c + dc < len(desc[0])
    )


def test_same_seed_same_map_and_other_seeds_differ() -> None:
    assert envs.random_map(8, 3) == envs.random_map(8, 3)
    assert envs.random_map((6, 9), 11, n_mines=4, n_powers=2) == envs.random_map(
        [6, 9], 11, n_mines=4, n_powers=2
    )
    maps = {tuple(envs.random_map(8, seed)) for seed in range(30)}
    assert len(maps) == 30


@pytest.mark.parametrize("size", [2, 3, 4, (4, 10), (10, 4), 7, 10])
def test_every_map_is_valid_solvable_and_as_asked(size) -> None:
    nrow, ncol = (size, size) if isinstance(size, int) else size
    for seed in range(60):
        desc = envs.random_map(size, seed)
        assert validate_map(desc) == desc  # one S, a G reachable without mines, <= 10 powers
        assert len(desc) == nrow and all(len(row) == ncol for row in desc)
        cells = "".join(desc)
        assert cells.count("S") == 1 and cells.count("G") == 1
        assert cells.count("P") <= 3 and safe_distance(desc) is not None
    for seed in range(10):
        if nrow * ncol >= 12:
            desc = envs.random_map(size, seed, n_mines=3, n_powers=2)
            assert "".join(desc).count("M") == 3 and "".join(desc).count("P") == 2


def test_the_family_is_interesting_on_average() -> None:
    """Far goals, mines beside the route, and powers on some maps: not corridors of free cells."""
    maps = [envs.random_map(10, seed) for seed in range(100)]
    assert np.median([safe_distance(desc) for desc in maps]) >= 8
    assert sum("P" in "".join(desc) for desc in maps) >= 50
    assert sum(mine_beside_a_shortest_route(desc) for desc in maps) >= 60


def test_gym_make_builds_the_generated_map() -> None:
    env = gym.make("RobotMaze-v0", random_map=[6, 9], map_seed=1003, n_mines=3, n_powers=2, slip=0.1)
    assert env.unwrapped.desc == envs.random_map((6, 9), 1003, n_mines=3, n_powers=2)
    assert env.unwrapped.slip == 0.1 and env.unwrapped.n_powers == 2
    assert env.observation_space.n == 54 * 4
    # the train.py form: `--set env.random_map=8 --set env.map_seed=1003` passes JSON values as kwargs
    assert gym.make("RobotMaze-v0", random_map=8, map_seed=1003).unwrapped.desc == envs.random_map(8, 1003)
    assert gym.make("RobotMaze-v0").unwrapped.desc == envs.DEFAULT_MAP


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"size": 0, "seed": 0}, "size"),
        ({"size": 33, "seed": 0}, "size"),
        ({"size": 1, "seed": 0}, "size 1x1"),
        ({"size": (3, 4, 5), "seed": 0}, "size"),
        ({"size": 2.5, "seed": 0}, "size"),
        ({"size": 5, "seed": -1}, "seed"),
        ({"size": 5, "seed": "x"}, "seed"),
        ({"size": 5, "seed": 0, "n_mines": -1}, "n_mines"),
        ({"size": 5, "seed": 0, "n_mines": 1.5}, "n_mines"),
        ({"size": 5, "seed": 0, "n_powers": 11}, "n_powers"),
        ({"size": 3, "seed": 0, "n_mines": 6, "n_powers": 2}, "n_mines=6 and n_powers=2 do not fit"),
        ({"size": 5, "seed": 0, "wall_fraction": 0.9}, "wall_fraction"),
        ({"size": 5, "seed": 0, "wall_fraction": True}, "wall_fraction"),
    ],
)
def test_bad_parameters_raise_value_error_naming_them(kwargs: dict, words: str) -> None:
    with pytest.raises(ValueError, match=words):
        envs.random_map(**kwargs)


def test_an_impossible_request_says_so() -> None:
    # the goal goes far from the start (the diagonal, in a 2x2), so two mines always cut it off
    with pytest.raises(ValueError, match="no solvable 2x2 map"):
        envs.random_map(2, 0, n_mines=2, n_powers=0)


def test_gym_make_refuses_mixed_or_orphan_map_arguments() -> None:
    with pytest.raises(ValueError, match="not both"):
        gym.make("RobotMaze-v0", desc=["SG"], random_map=4)
    with pytest.raises(ValueError, match="need random_map"):
        gym.make("RobotMaze-v0", map_seed=3)
    with pytest.raises(ValueError, match="n_powers"):
        gym.make("RobotMaze-v0", random_map=4, n_powers=20)

"""RobotMaze-v0 against the contract: API compliance, P vs step, encoding, rewards, map validation.

The exact solver's tests are in test_maze_solver.py.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import math
import warnings
from collections import Counter, deque

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.toy_text.utils import categorical_sample
from gymnasium.utils import seeding
from gymnasium.utils.env_checker import check_env

import envs
from envs import DEFAULT_MAP, RobotMazeEnv
from envs.robot_maze import CELL_SIZE, COLOURS, ROBOT_COLOUR

UP, RIGHT, DOWN, LEFT = 0, 1, 2, 3


def reachable_states(env: RobotMazeEnv) -> list[int]:
    """Every state reachable from the start through P (with any slip), in BFS order."""
    seen, todo = {env.start_state}, deque([env.start_state])
    while todo:
        s = todo.popleft()
        for a in range(4):
            for _, s2, _, _ in env.P[s][a]:
                if s2 not in seen:
                    seen.add(s2)
                    todo.append(s2)
    return sorted(seen)


def is_terminal_cell(env: RobotMazeEnv, s: int) -> bool:
    row, col, _ = env.decode(s)
    return env.desc[row][col] in "GM"


# --- gymnasium API ---------------------------------------------------------------------------------


@pytest.mark.parametrize("slip", [0.0, 0.3])
def test_check_env_passes_without_warnings(slip: float) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make("RobotMaze-v0", slip=slip).unwrapped)
        check_env(RobotMazeEnv(slip=slip), skip_render_check=True)


def test_check_env_with_render_modes() -> None:
    for mode in ("ansi", "rgb_array"):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(gym.make("RobotMaze-v0", render_mode=mode).unwrapped)


def test_render_ansi_text_is_stable() -> None:
    env = gym.make("RobotMaze-v0", desc=["SP.", "#.G"], render_mode="ansi")
    env.reset(seed=0)
    with contextlib.redirect_stdout(io.StringIO()):  # not a tty: plain text, no colour codes
        assert env.render() == "\nRP.\n#.G\n"
        env.step(RIGHT)  # collect the power: it is then drawn as free
        assert env.render() == "  (Right)\nSR.\n#.G\n"


def test_render_rgb_array_draws_tiles_and_robot() -> None:
    env = gym.make("RobotMaze-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    nrow, ncol = len(DEFAULT_MAP), len(DEFAULT_MAP[0])
    assert frame.shape == (nrow * CELL_SIZE, ncol * CELL_SIZE, 3) and frame.dtype == np.uint8
    centre = CELL_SIZE // 2
    assert tuple(frame[centre, centre]) == ROBOT_COLOUR  # robot on S at (0, 0)
    power = env.unwrapped.powers[0]
    pixel = (power[0] * CELL_SIZE + centre, power[1] * CELL_SIZE + 3)
    assert tuple(frame[pixel]) == COLOURS["P"]
    u = env.unwrapped
    u.s = u.encode(power[0], power[1] - 1, u.full_mask)
    env.step(RIGHT)  # onto the first power: used up, drawn as free
    assert tuple(env.render()[pixel]) == COLOURS["."]
    edge = gym.make(
        "RobotMaze-v0", desc=["S.P", "...", "..G"], render_mode="rgb_array"
    )  # a power at the edge
    edge.reset(seed=0)
    border = edge.render()[:, -1].copy()
    for action in (RIGHT, RIGHT, DOWN):  # collect it and leave its cell
        edge.step(action)
    np.testing.assert_array_equal(edge.render()[:, -1], border)  # the outer grid line stays


def test_human_render_mode_goes_through_gymnasium_wrapper() -> None:
    with pytest.raises(ValueError, match="render_mode"):
        RobotMazeEnv(render_mode="human")
    with pytest.warns(UserWarning, match="HumanRendering"):
        env = gym.make("RobotMaze-v0", render_mode="human")
    assert isinstance(env, gym.wrappers.HumanRendering)
    assert env.unwrapped.render_mode == "rgb_array"


def test_registration_is_idempotent_and_kwargs_pass_through() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        importlib.reload(envs)
        importlib.import_module("envs")
    spec = gym.spec("RobotMaze-v0")
    assert spec.max_episode_steps == 100 and spec.entry_point == "envs.robot_maze:RobotMazeEnv"
    env = gym.make("RobotMaze-v0", desc=("S.G", "M.."), slip=0.25, render_mode="ansi")
    assert env.unwrapped.desc == ["S.G", "M.."] and isinstance(env.unwrapped.desc, list)
    assert env.unwrapped.slip == 0.25 and env.render_mode == "ansi"
    assert gym.make("RobotMaze-v0").unwrapped.desc == DEFAULT_MAP


# --- P against step --------------------------------------------------------------------------------


@pytest.mark.parametrize("slip", [0.0, 0.3, 1.0])
def test_P_is_a_distribution_and_terminal_cells_absorb(slip: float) -> None:
    env = RobotMazeEnv(slip=slip)
    assert len(env.P) == env.observation_space.n == env.n_cells * 2**3
    for s in range(env.observation_space.n):
        for a in range(4):
            outcomes = env.P[s][a]
            assert math.isclose(sum(p for p, *_ in outcomes), 1.0, abs_tol=1e-12)
            if slip == 0.0:
                assert len(outcomes) == 1 and outcomes[0][0] == 1.0
            row, col, _ = env.decode(s)
            if env.desc[row][col] in "GM#":
                assert outcomes == [(1.0, s, 0.0, True)]


def test_slip_sends_half_each_way_perpendicular() -> None:
    # From (1,1) of an open 3x3 map, "up" with slip 0.3: up 0.7, left 0.15, right 0.15.
    env = RobotMazeEnv(["S..", "...", "..G"], slip=0.3)
    got = {env.decode(s2)[:2]: p for p, s2, _, _ in env.P[env.encode(1, 1, 0)][UP]}
    assert got == pytest.approx({(0, 1): 0.7, (1, 0): 0.15, (1, 2): 0.15})


def test_deterministic_step_matches_P_for_every_reachable_state() -> None:
    env = RobotMazeEnv()
    env.reset(seed=0)
    for s in reachable_states(env):
        if is_terminal_cell(env, s):
            continue
        for a in range(4):
            env.s = s
            s2, r, terminated, truncated, info = env.step(a)
            assert [(info["prob"], s2, r, terminated)] == env.P[s][a] and truncated is False
            assert type(s2) is int and type(r) is float


def test_slippery_step_frequencies_match_P() -> None:
    env = RobotMazeEnv(slip=0.3)
    env.reset(seed=123)
    n = 4000
    # Start, beside a wall, beside a mine (bottom row), and beside a power.
    for row, col in [(0, 0), (2, 2), (6, 2), (4, 5)]:
        for a in range(4):
            s = env.encode(row, col, env.full_mask)
            expected = Counter()
            for p, s2, r, t in env.P[s][a]:
                expected[s2, r, t] += p
            counts = Counter()
            for _ in range(n):
                env.s = s
                s2, r, t, _, _ = env.step(a)
                counts[s2, r, t] += 1
            assert set(counts) <= set(expected)
            for key, p in expected.items():
                assert abs(counts[key] / n - p) < 0.03, (row, col, a, key)


def test_same_seed_gives_same_trajectory() -> None:
    def trajectory(seed: int) -> list[tuple]:
        env = gym.make("RobotMaze-v0", slip=0.3)
        env.reset(seed=seed)
        env.action_space.seed(seed)
        out = []
        for _ in range(300):
            step = env.step(env.action_space.sample())
            out.append(step[:4])
            if step[2] or step[3]:
                out.append(env.reset())
        return out

    assert trajectory(7) == trajectory(7)
    assert trajectory(7) != trajectory(8)


def test_sampling_matches_frozenlakes_categorical_sample() -> None:
    # A reference sampler: gymnasium's own categorical_sample over P, one draw per reset (as FrozenLake).
    env = RobotMazeEnv(slip=0.3)
    rng, _ = seeding.np_random(5)
    actions = np.random.default_rng(0).integers(0, 4, 3000).tolist()
    env.reset(seed=5)
    categorical_sample(env.initial_state_distrib, rng)
    s = env.start_state
    for a in actions:
        p, s2, r, t = env.P[s][a][categorical_sample([o[0] for o in env.P[s][a]], rng)]
        assert env.step(a) == (s2, r, t, False, {"prob": p})
        s = s2
        if t:
            env.reset()
            s = int(categorical_sample(env.initial_state_distrib, rng))


# --- observation index and rewards -----------------------------------------------------------------


def test_observation_index_and_power_bitmask() -> None:
    # Powers in row-major order: bit 0 at (0,1), bit 1 at (0,3). n_cells = 8, so index = mask*8 + cell.
    env = RobotMazeEnv(["SP.P", "#..G"])
    assert env.observation_space.n == 8 * 4 and env.powers == [(0, 1), (0, 3)]
    obs, info = env.reset(seed=0)
    assert obs == 3 * 8 + 0 and info == {"prob": 1}  # both powers present: mask 0b11
    steps = [
        (RIGHT, 2 * 8 + 1, 1.0),  # collect bit 0 at (0,1): mask 0b10
        (LEFT, 2 * 8 + 0, -1.0),  # back on S
        (RIGHT, 2 * 8 + 1, -1.0),  # the used power now counts as free
        (RIGHT, 2 * 8 + 2, -1.0),
        (RIGHT, 0 * 8 + 3, 1.0),  # collect bit 1 at (0,3): mask 0
    ]
    for action, index, reward in steps:
        obs, r, terminated, truncated, _ = env.step(action)
        assert (obs, r, terminated, truncated) == (index, reward, False, False)
    assert env.decode(obs) == (0, 3, 0) and env.encode(0, 3, 0) == obs
    assert env.step(DOWN)[:3] == (0 * 8 + 7, 100.0, True)


def test_step_rewards() -> None:
    env = RobotMazeEnv(["#S.", "MG."])
    start = env.reset(seed=0)[0]
    assert env.step(LEFT)[:3] == (start, -1.0, False)  # into a wall: stays, -1
    assert env.step(UP)[:3] == (start, -1.0, False)  # off the grid: stays, -1
    assert env.step(DOWN)[1:3] == (100.0, True)  # goal
    env.reset()
    assert env.step(RIGHT)[1:3] == (-1.0, False)
    assert env.step(DOWN)[1:3] == (-1.0, False)
    obs, r, terminated, _, _ = env.step(LEFT)
    assert env.decode(obs)[:2] == (1, 1) and (r, terminated) == (100.0, True)
    env2 = RobotMazeEnv(["S.", "MG"])
    env2.reset(seed=0)
    assert env2.step(DOWN)[1:3] == (-100.0, True)  # mine


def test_time_limit_truncates_at_100_steps() -> None:
    env = gym.make("RobotMaze-v0")
    env.reset(seed=0)
    for t in range(1, 101):
        _, r, terminated, truncated, _ = env.step(UP)  # S is in the top row: bump forever
        assert r == -1.0 and not terminated
        assert truncated == (t == 100)


# --- bad maps and arguments ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("desc", "words"),
    [
        pytest.param("S.G", "list of strings", id="a-string-not-a-list"),
        pytest.param(["S.G", 3], "list of strings", id="a-row-not-a-string"),
        pytest.param([], "empty", id="no-rows"),
        pytest.param([""], "empty", id="empty-row"),
        pytest.param(["S.G", ".x."], "unknown character 'x' in map at row 1, col 1", id="unknown-char"),
        pytest.param(["S.G", ".."], "ragged", id="ragged-rows"),
        pytest.param(["", "SG"], "ragged map: row 1 has length 2 but row 0 has 0", id="empty-first-row"),
        pytest.param(["..G", "..."], "no start", id="no-start"),
        pytest.param(["S.G", "..S"], "several start", id="several-starts"),
        pytest.param(["S..", "..."], "no goal", id="no-goal"),
        pytest.param(
            ["S.M.G"], "reachable from the start 'S': walls '#' and mines 'M'", id="goal-behind-a-mine"
        ),
        pytest.param(["S#G", ".#."], "reachable from the start 'S': walls '#' cut", id="goal-walled-off"),
        pytest.param(["SPPPPPPPPPPPG"], "at most 10 powers", id="eleven-powers"),
    ],
)
def test_bad_map_raises_value_error(desc, words: str) -> None:
    with pytest.raises(ValueError, match=words):
        RobotMazeEnv(desc)
    with pytest.raises(ValueError, match=words):
        gym.make("RobotMaze-v0", desc=desc)


def test_ten_powers_and_mine_beside_the_path_are_fine() -> None:
    env = RobotMazeEnv(["SPPPPPPPPPPG", "MMMMMMMMMMM."])
    assert env.observation_space.n == 24 * 2**10


@pytest.mark.parametrize("slip", [-0.1, 1.5, float("nan"), "0.3", None])
def test_bad_slip_raises_value_error(slip) -> None:
    with pytest.raises(ValueError, match="slip"):
        RobotMazeEnv(slip=slip)


def test_bad_render_mode_and_action_raise_value_error() -> None:
    with pytest.raises(ValueError, match="render_mode"):
        RobotMazeEnv(render_mode="video")
    env = RobotMazeEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(4)

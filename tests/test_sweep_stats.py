"""The pure parts of many-seed runs: parsing seeds and grids, and the aggregate statistics by hand."""

from __future__ import annotations

import numpy as np
import pytest

from agents import make_agent
from experiment.inputs import parse_seeds
from experiment.stats import aggregate, bootstrap_ci, iqm
from experiment.sweep import parse_grid, plan_runs, point_name, run_sweep


def test_parse_seeds() -> None:
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert parse_seeds("1,3,7") == [1, 3, 7]
    assert parse_seeds("0-2, 9") == [0, 1, 2, 9]
    for bad in ("", "a", "4-1", "1,1", "0-", "1,,2", "1,2,"):
        with pytest.raises(ValueError, match="--seeds"):
            parse_seeds(bad)


def test_parse_grid_is_the_product() -> None:
    grid = parse_grid(["learning_rate=0.1,0.5", "gamma=0.9,0.99"])
    assert grid == [
        {"learning_rate": "0.1", "gamma": "0.9"},
        {"learning_rate": "0.1", "gamma": "0.99"},
        {"learning_rate": "0.5", "gamma": "0.9"},
        {"learning_rate": "0.5", "gamma": "0.99"},
    ]
    assert point_name(grid[1]) == "learning_rate=0.1,gamma=0.99"
    assert parse_grid([]) == [{}]
    for bad in (["lr"], ["=1"], ["lr="], ["lr=1", "lr=2"], ["lr=0.1,0.5,0.1"], ["lr=0.1,,0.2"], ["lr=0.1,"]):
        with pytest.raises(ValueError, match="--grid"):
            parse_grid(bad)


MAZE_ID = "RobotMaze-v0"


def test_grid_values_may_be_lists_and_a_grid_key_may_not_be_set_too() -> None:
    plan = {"agent": "td3", "env": "Pendulum-v1", "seeds": [0], "sets": [], "options": {}}
    plan["grid"] = ["hidden=[64,64],[32]", "env.max_episode_steps=50"]
    runs = plan_runs(plan)
    assert [r["spec"]["hyperparameters"]["hidden"] for r in runs] == [(64, 64), (32,)]
    assert [r["folder"] for r in runs] == [
        "hidden=[64,64],env.max_episode_steps=50/seed_0",
        "hidden=[32],env.max_episode_steps=50/seed_0",
    ]
    maze = {"agent": "q-learning", "env": "RobotMaze-v0", "seeds": [0], "options": {}}
    runs = plan_runs({**maze, "grid": ["env.random_map=[4,5],[5,6]"], "sets": []})
    assert [r["spec"]["env_kwargs"]["random_map"] for r in runs] == [[4, 5], [5, 6]]
    with pytest.raises(ValueError, match="--set learning_rate and --grid learning_rate: give one of them"):
        run_sweep("q-learning", MAZE_ID, seeds=[0], grid=["learning_rate=0.1"], sets=["learning_rate=1"])
    # an older plan that had both still plans (and resumes) as it ran: the grid's value wins
    runs = plan_runs({**maze, "grid": ["learning_rate=0.1,0.2"], "sets": ["learning_rate=0.3"]})
    assert [r["spec"]["hyperparameters"]["learning_rate"] for r in runs] == [0.1, 0.2]
    for bad in ("[64,64", "64],[32", "[1,[2]"):
        with pytest.raises(ValueError, match="unbalanced brackets"):
            parse_grid([f"hidden={bad}"])


def test_grid_points_are_the_values_the_runs_use() -> None:
    """Parsed as --set parses them: the agent's Config types a hyperparameter, JSON an env argument."""
    grid = ["learning_rate=0.1,0.50", "epsilon_decay_steps=1000", "env.slip=0,0.2"]
    plan = {
        "agent": "q-learning",
        "env": "RobotMaze-v0",
        "seeds": [0],
        "grid": grid,
        "sets": [],
        "options": {},
        "version": 2,  # a plan of today's: an older one with epsilon_decay_steps on a preset is refused
    }
    runs = plan_runs(plan)
    assert [r["point"] for r in runs] == [
        {"learning_rate": 0.1, "epsilon_decay_steps": 1000, "env.slip": 0},
        {"learning_rate": 0.1, "epsilon_decay_steps": 1000, "env.slip": 0.2},
        {"learning_rate": 0.5, "epsilon_decay_steps": 1000, "env.slip": 0},
        {"learning_rate": 0.5, "epsilon_decay_steps": 1000, "env.slip": 0.2},
    ]
    assert all(type(r["point"]["epsilon_decay_steps"]) is int for r in runs)
    for r in runs:
        used = r["spec"]["hyperparameters"]
        assert r["point"]["learning_rate"] == used["learning_rate"]
        assert r["point"]["env.slip"] == r["spec"]["env_kwargs"]["slip"]
    assert runs[3]["folder"] == "learning_rate=0.50,epsilon_decay_steps=1000,env.slip=0.2/seed_0"


def test_iqm_by_hand() -> None:
    # n = 8: drop int(8/4) = 2 from each end -> mean of 3, 4, 5, 6 = 4.5
    assert iqm([8, 1, 7, 2, 6, 3, 5, 4]) == 4.5
    # n = 5: drop 1 from each end -> mean of 2, 3, 4 = 3 (the outlier 100 is gone)
    assert iqm([100, 2, 3, 4, 1]) == 3.0
    # n = 3: int(0.75) = 0, nothing dropped
    assert iqm([1, 2, 6]) == 3.0


def test_aggregate_by_hand() -> None:
    agg = aggregate([1.0, 2.0, 3.0, 4.0, 100.0])
    assert agg["n"] == 5
    assert agg["mean"] == 22.0
    assert agg["median"] == 3.0
    assert agg["iqm"] == 3.0
    assert agg["ci95_low"] <= agg["iqm"] <= agg["ci95_high"]


def test_bootstrap_interval_is_repeatable_and_shrinks_with_more_runs() -> None:
    rng = np.random.default_rng(0)
    few, many = rng.normal(size=5), rng.normal(size=200)
    assert bootstrap_ci(few) == bootstrap_ci(few)
    width_few = np.subtract(*bootstrap_ci(few)[::-1])
    width_many = np.subtract(*bootstrap_ci(many)[::-1])
    assert 0 < width_many < width_few
    assert bootstrap_ci([7.0]) == (7.0, 7.0)
    # identical values: no spread at all
    assert bootstrap_ci([2.0, 2.0, 2.0, 2.0]) == (2.0, 2.0)


def test_bootstrap_interval_of_a_worked_example() -> None:
    """Two runs, 0 and 1. A resample of two is {0,0}, {0,1} or {1,1}: its IQM (nothing trimmed at n = 2) is
    0, 0.5 or 1 with probabilities 1/4, 1/2, 1/4. Of 2000 resamples some 500 are 0 and some 500 are 1, so the
    2.5th and 97.5th percentiles are exactly 0 and 1; an 80% interval takes its 10th and 90th percentiles of
    the same 2000 draws (seed 0), which are counted here directly."""
    assert bootstrap_ci([0.0, 1.0]) == (0.0, 1.0)
    draws = np.random.default_rng(0).integers(2, size=(2000, 2)).mean(axis=1)
    zeros, ones = int((draws == 0).sum()), int((draws == 1).sum())
    assert zeros > 200 and ones > 200  # each end holds more than 10%: the 80% interval is [0, 1] as well
    assert bootstrap_ci([0.0, 1.0], confidence=0.8) == (0.0, 1.0)
    # a 20% interval (40th-60th percentiles) lies inside the middle half of the draws, all 0.5
    assert zeros < 800 and ones < 800
    assert bootstrap_ci([0.0, 1.0], confidence=0.2) == (0.5, 0.5)


def test_a_sweep_refuses_bad_values_before_any_run_and_leaves_no_out(tmp_path) -> None:
    """Range checks (the agent's Config, the env, the counts, the spaces) and --workers, before any worker."""
    with pytest.raises(ValueError, match="seeds are non-negative"):
        parse_seeds("-3")
    with pytest.raises(ValueError, match=r"--seeds: dqn takes seeds below 4294967296 \(Keras's limit\)"):
        run_sweep("dqn", "CartPole-v1", seeds=[2**32], grid=[], out=tmp_path / "big", verbose=False)
    assert not (tmp_path / "big").exists()
    assert make_agent("q-learning", "RobotMaze-v0", seed=2**40).seed == 2**40  # numpy takes any; Keras not
    plan = {"agent": "q-learning", "env": "RobotMaze-v0", "seeds": [0], "grid": [], "options": {}}
    for sets, message in (
        (["learning_rate=-1"], "learning_rate must be > 0"),
        (["env.slip=5"], "slip must be a probability"),
    ):
        with pytest.raises(ValueError, match=message):
            plan_runs({**plan, "sets": sets})
    with pytest.raises(ValueError, match="--eval-episodes must be a positive integer"):
        plan_runs({**plan, "sets": [], "options": {"eval_episodes": 0}})
    with pytest.raises(ValueError, match="needs a one-dimensional Box action space"):
        plan_runs({**plan, "agent": "td3", "env": "CartPole-v1", "sets": []})
    out = tmp_path / "sweep"
    with pytest.raises(ValueError, match="--workers must be a positive integer"):
        run_sweep("q-learning", "RobotMaze-v0", seeds=[0], grid=[], out=out, workers=0, verbose=False)
    assert not out.exists()


def test_bootstrap_interval_does_not_depend_on_the_order_of_the_runs() -> None:
    """A parallel benchmark collects runs in the order they finish; the table prints them by seed. The
    interval must be the one a reader recomputes from the printed per-seed values, in any order."""
    values = [28_000.0, 41_000.0, 30_500.0, 35_000.0, 29_000.0, 52_000.0, 31_000.0, 33_500.0]
    orders = [values, sorted(values), sorted(values, reverse=True), values[3:] + values[:3]]
    assert len({bootstrap_ci(v) for v in orders}) == 1


def test_iqm_of_values_with_a_nan_is_nan() -> None:
    """Sorted last, a NaN would be trimmed away unseen (2.5 for [1, 2, 3, nan]); scipy's trim_mean: NaN."""
    assert np.isnan(iqm([1.0, 2.0, 3.0, float("nan")]))
    assert np.isnan(aggregate([1.0, 2.0, 3.0, float("nan")])["iqm"])

"""A tabular save whose tables hold NaN, infinities or text is refused on load, naming the table.

Found by a contract check: a tables.npz with a NaN in q_table loaded without a word, predicted action 0
everywhere, and the next learn() died in numpy's words ("high <= 0"); train.py --resume printed just that.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agents import QLearning, TabularActorCritic, load_agent
from experiment.cli import main

MAZE = "RobotMaze-v0"


def damage(folder: Path, name: str, value: object) -> None:
    """Rewrite one table of `folder`'s tables.npz with one entry set to `value` (the rest as saved)."""
    tables = dict(np.load(folder / "tables.npz", allow_pickle=False))
    table = tables[name].astype(np.float64 if isinstance(value, float) else np.str_)
    table.flat[0] = value
    tables[name] = table
    np.savez(folder / "tables.npz", **tables)


@pytest.mark.parametrize(
    ("cls", "name", "value"),
    [
        (QLearning, "q_table", float("nan")),
        (TabularActorCritic, "values", float("inf")),
        (TabularActorCritic, "preferences", float("-inf")),
        (QLearning, "q_table", "x"),
    ],
)
def test_a_table_that_is_not_finite_numbers_is_refused_naming_it(
    tmp_path: Path, cls: type, name: str, value: object
) -> None:
    cls(MAZE, seed=0).learn(200).save(tmp_path / "s")
    damage(tmp_path / "s", name, value)
    with pytest.raises(ValueError, match=rf"tables\.npz: {name} "):
        load_agent(tmp_path / "s")


def test_an_undamaged_save_still_loads_and_learns_alike(tmp_path: Path) -> None:
    agent = QLearning(MAZE, seed=0).learn(300)
    agent.save(tmp_path / "s")
    a, b = load_agent(tmp_path / "s"), load_agent(tmp_path / "s")
    assert np.array_equal(a.q_table, agent.q_table)
    assert a.learn(300).episode_returns == b.learn(300).episode_returns


def test_the_cli_refuses_a_nan_table_with_one_line_and_status_2(tmp_path: Path, capsys) -> None:
    QLearning(MAZE, seed=0).learn(200).save(tmp_path / "s")
    damage(tmp_path / "s", "q_table", float("nan"))
    status = main(["--resume", str(tmp_path / "s"), "--timesteps", "100", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert status == 2
    assert len(err.splitlines()) == 1 and "q_table" in err and "high <= 0" not in err, err


def test_an_episode_history_with_a_nan_return_is_refused_naming_it(tmp_path: Path) -> None:
    """Training refuses a non-finite reward, so a NaN return is damage: it loaded into episode_returns."""
    QLearning(MAZE, seed=0).learn(300).save(tmp_path / "s")
    episodes = dict(np.load(tmp_path / "s" / "episodes.npz", allow_pickle=False))
    episodes["returns"] = episodes["returns"].astype(np.float64)
    episodes["returns"][0] = np.nan
    np.savez(tmp_path / "s" / "episodes.npz", **episodes)
    with pytest.raises(ValueError, match=r"episodes\.npz: returns is not numbers, or not all finite"):
        load_agent(tmp_path / "s")

"""Flags that would cancel or ignore each other are refused in one line (exit 2), before any run starts.

Found by an rl-zoo3 user's audit: `--map A --set desc_file=B` used A without a word, as did a key given to
--set twice; --map was passed to FrozenLake as its `desc`; `--grid` without `--seeds` ran a sweep on seed 0;
`--eval-every 0 --stop-when-solved` could never stop; `--grid gamma=0.9,0.90` ran one value twice.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from experiment.cli import main

MAZE = ["--agent", "q-learning", "--env", "RobotMaze-v0", "--timesteps", "1000", "--no-progress"]


@pytest.mark.parametrize(
    ("extra", "says"),
    [
        (
            ["--map", "A.map", "--set", "desc_file=B.map"],
            "the maze map is given twice (--map PATH, --set desc_file=PATH and --set env.desc=[...] each",
        ),
        (["--set", "gamma=0.9", "--set", "gamma=0.5"], "--set gamma is given twice: give it once"),
        (["--map", "{A}", "--set", 'env.desc=["S..G"]'], "the maze map is given twice"),
        (["--grid", "gamma=0.9,0.5"], "--grid goes only with --seeds (a sweep)"),
        (["--eval-every", "0", "--stop-when-solved"], "--stop-when-solved needs evaluations"),
        (["--seeds", "0-1", "--grid", "gamma=0.9,0.90"], "--grid gamma lists 0.90 twice"),
        (["--stop-when-solved"], "--stop-when-solved needs a reward threshold, and RobotMaze-v0 has none"),
    ],
)
def test_conflicting_flags_are_refused(tmp_path: Path, capsys, extra: list[str], says: str) -> None:
    (tmp_path / "A.map").write_text("S.G\n")
    (tmp_path / "B.map").write_text("S..G\n")
    extra = [e.format(A=tmp_path / "A.map", B=tmp_path / "B.map") for e in extra]
    assert main([*MAZE, *extra, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0], err
    assert not (tmp_path / "out").exists()


def test_a_maze_map_is_refused_for_another_env(tmp_path: Path, capsys) -> None:
    (tmp_path / "a.map").write_text("S.G\n")
    args = ["--agent", "q-learning", "--env", "FrozenLake-v1", "--map", str(tmp_path / "a.map")]
    assert main([*args, "--out", str(tmp_path / "out")]) == 2
    assert "--map is a RobotMaze-v0 map file, not an argument of FrozenLake-v1" in capsys.readouterr().err


def test_a_finished_run_of_a_sweep_is_not_resumed_in_place(tmp_path: Path, capsys) -> None:
    """Its model/ moved on while its result.json and the sweep's summary.json kept the old figures."""
    sweep = ["--agent", "q-learning", "--env", "FrozenLake-v1", "--seeds", "0-1", "--timesteps", "500"]
    assert main([*sweep, "--no-progress", "--out", str(tmp_path / "sweep")]) == 0
    capsys.readouterr()
    for folder in ("seed_0", "seed_0/model"):
        assert main(["--resume", str(tmp_path / "sweep" / folder), "--timesteps", "500"]) == 2
        assert "is a finished run of the sweep in" in capsys.readouterr().err


def test_a_resume_that_could_never_stop_when_solved_is_refused(tmp_path: Path, capsys) -> None:
    assert main([*MAZE, "--out", str(tmp_path / "run")]) == 0
    capsys.readouterr()
    resume = [
        "--resume",
        str(tmp_path / "run"),
        "--timesteps",
        "500",
        "--eval-every",
        "0",
        "--stop-when-solved",
    ]
    assert main(resume) == 2
    assert "--stop-when-solved needs evaluations" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("flags", "says"),
    [
        (["--hyperparams", "gamma:0.9"], "(rl-zoo3's --hyperparams here: --set KEY=VALUE)"),
        (["-f", "logs", "--env-kwargs", "slip:0.1"], "(rl-zoo3's --env-kwargs here: --set env.KEY=VALUE; "),
        (["--hyperparams=gamma:0.9"], "(rl-zoo3's --hyperparams here: --set KEY=VALUE)"),
        (["--bogus"], "unrecognized arguments: --bogus (see --help)"),
    ],
)
def test_rl_zoo3_flags_we_spell_otherwise_are_named(
    tmp_path: Path, capsys, flags: list[str], says: str
) -> None:
    with pytest.raises(SystemExit) as stop:
        main([*MAZE, *flags, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert stop.value.code == 2 and len(err) == 1 and says in err[0], err


def test_a_resume_asked_to_stop_when_solved_on_an_env_without_a_threshold_is_refused(tmp_path, capsys):
    """As a new run is: RobotMaze-v0 has no reward threshold, so the resume would never stop."""
    out = tmp_path / "run"
    assert main([*MAZE, "--eval-every", "500", "--out", str(out)]) == 0
    before = sorted((p, p.stat().st_mtime_ns) for p in out.rglob("*"))
    capsys.readouterr()
    assert main(["--resume", str(out), "--timesteps", "500", "--stop-when-solved"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["train.py: error: --stop-when-solved needs a reward threshold, and RobotMaze-v0 has none"]
    assert sorted((p, p.stat().st_mtime_ns) for p in out.rglob("*")) == before

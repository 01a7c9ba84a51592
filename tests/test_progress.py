"""train.py's progress bar (rich, on stderr) keeps its numbers whole on a narrow terminal."""

from __future__ import annotations

from pathlib import Path

import pytest

from experiment.cli import main


@pytest.mark.parametrize("columns", [60, 120])
def test_the_step_count_survives_a_narrow_terminal(tmp_path: Path, capsys, monkeypatch, columns: int) -> None:
    """At 60 columns the bar kept five of its cells and cut the step count to "200…" (20000/20000), a number
    that reads as another; the bar now gives way first, and a wide terminal shows it as before."""
    monkeypatch.setenv("COLUMNS", str(columns))
    args = ["--agent", "q-learning", "--env", "RobotMaze-v0", "--timesteps", "20000", "--eval-every", "0"]
    assert main([*args, "--out", str(tmp_path / "run")]) == 0
    [line] = [line for line in capsys.readouterr().err.splitlines() if line.startswith("training")]
    assert len(line) <= columns and "20000/20000" in line and " steps/s mean return " in line, line
    assert ("━" * 20 in line) == (columns > 100), line

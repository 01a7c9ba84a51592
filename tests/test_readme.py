"""The README's Python examples run as written and do what their comments say (found by a new user's audit:
the tour saved and evaluated an agent it had not trained)."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BLOCKS = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)


def _run(code: str, cwd: Path) -> list[str]:
    """The code in a fresh interpreter, as a user pastes it; its stdout's lines."""
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=600,
        env={**os.environ, "PYTHONPATH": str(ROOT), "TF_CPP_MIN_LOG_LEVEL": "2"},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout.splitlines()


def test_the_readme_has_its_three_python_examples() -> None:
    assert [b.splitlines()[0] for b in BLOCKS] == [
        "import gymnasium as gym",
        "import keras",
        "import gymnasium as gym",
    ]
    assert "random_map=8, map_seed=1003" in BLOCKS[2]


@pytest.mark.slow
def test_the_tour_trains_solves_saves_and_loads(tmp_path: Path) -> None:
    """The tour stops at a 20-episode training mean of 475; its greedy agent, and the same agent loaded
    back, then play CartPole well (seed 0; a near-solved policy is enough, the exact returns vary by CPU)."""
    lines = _run(BLOCKS[0], tmp_path)
    trained, loaded = ast.literal_eval(lines[-3]), ast.literal_eval(lines[-2])
    assert len(trained) == 10 and len(loaded) == 20
    assert sum(trained) / 10 >= 400 and sum(loaded) / 20 >= 400, (trained, loaded)
    assert (tmp_path / "saves" / "cartpole" / "config.json").is_file()
    assert ast.literal_eval(lines[-1])["n_steps"] == 10  # the preset's, not the tour's own 5


@pytest.mark.slow
def test_extending_and_random_map_examples_run(tmp_path: Path) -> None:
    _run(BLOCKS[1], tmp_path)
    assert (tmp_path / "saves" / "wide" / "actor.keras").is_file()
    _run(BLOCKS[2] + "print(env.unwrapped.desc)", tmp_path)  # as written: its own imports

"""train.py with a Box-action agent (TD3): a run folder, --resume of the run, --evaluate of its save."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.slow
def test_train_py_trains_resumes_and_evaluates_td3(tmp_path):
    """The CLI for a Box-action agent: --json, the run folder, --resume of the run, --evaluate of its save."""
    train = str(Path(__file__).resolve().parents[1] / "train.py")
    sets = ["--set", "learning_starts=100", "--set", "hidden=16,16", "--set", "batch_size=16"]
    # short evaluations: the acting, not the mechanics under test, was most of this test's minute and a half
    quick = ["--eval-every", "100", "--eval-episodes", "1", "--episodes", "2"]
    first = [train, "--agent", "td3", "--env", "Pendulum-v1", "--timesteps", "400", *sets, *quick, "--json"]
    folder = str(tmp_path / "run")
    runs = [
        [*first, "--out", folder, "--no-progress"],
        [train, "--resume", folder, "--timesteps", "200", "--episodes", "2", "--json", "--no-progress"],
        [train, "--evaluate", folder, "--episodes", "2", "--json"],
    ]
    results = []
    for args in runs:
        done = subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        results.append(json.loads(done.stdout.strip().splitlines()[-1]))
    assert (results[0]["agent"], results[0]["num_timesteps"]) == ("td3", 400)
    assert results[1]["num_timesteps"] == 600
    assert (tmp_path / "run" / "model" / "critic_2.keras").is_file()
    assert (tmp_path / "run" / "metrics.csv").read_text().count("\n") > 3
    assert len(results[2]["returns"]) == 2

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


def test_a_budget_within_learning_starts_is_warned_of_in_one_line(tmp_path, capsys):
    """`--agent td3 --env Pendulum-v1 --timesteps 2000` never updated (the preset, rl-zoo3's, waits 10,000
    steps) and said nothing: its return was the untrained actor's. It now warns, once, naming both numbers;
    a sweep's driver says it once for all its runs; bad input is still its one error line."""
    from experiment.cli import main

    args = ["--agent", "td3", "--env", "Pendulum-v1", "--timesteps", "50", "--eval-every", "0"]
    args += ["--episodes", "1", "--set", "hidden=8", "--no-progress"]
    said = "the agent acts at random and never updates (a budget above learning_starts, or --set"
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    warned = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert len(warned) == 1 and warned[0].startswith(
        f"train.py: warning: learning_starts=10000 and the run ends at step 50: {said}"
    ), warned
    assert main([*args, "--set", "learning_starts=10", "--out", str(tmp_path / "b")]) == 0
    assert "warning" not in capsys.readouterr().err
    assert main([*args, "--set", "tau=-1", "--out", str(tmp_path / "c")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == ["train.py: error: TD3: tau must be > 0, got -1.0"]
    sweep = [
        "--agent",
        "dqn",
        "--env",
        "CartPole-v1",
        "--seeds",
        "0-1",
        "--timesteps",
        "50",
        "--workers",
        "1",
    ]
    assert main([*sweep, "--eval-every", "0", "--episodes", "1", "--out", str(tmp_path / "s")]) == 0
    warned = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    runs = "train.py: warning: learning_starts=1000 and its runs end at step 50"
    assert warned == [f"{runs}: {said} learning_starts=N below it, learns)"]

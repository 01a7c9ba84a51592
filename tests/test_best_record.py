"""run.json's record of the best evaluation describes the save in best/, even after a run dies between two
checkpoints: a resume compares its evaluations with that record, so a stale one lets a worse model replace
the best save (and `--json` reports a best_step that best/ does not hold)."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import pytest

from envs.robot_maze import RobotMazeEnv
from experiment.inputs import UsageError
from experiment.runs import RunSpec, resume_run, start_run


class CrashingMaze(RobotMazeEnv):
    """The maze whose first instance (the training env: a run makes it before its evaluation env) raises
    at its `crash_at`-th step, as a simulator that dies mid-run would."""

    first: CrashingMaze | None = None

    def __init__(self, crash_at: int = 0, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.crash_at, self.steps = crash_at, 0
        if CrashingMaze.first is None:
            CrashingMaze.first = self

    def step(self, action: Any) -> Any:
        self.steps += 1
        if self is CrashingMaze.first and self.steps == self.crash_at:
            raise RuntimeError("the simulator died")
        return super().step(action)


gym.register("CrashingMaze-v0", entry_point=CrashingMaze, max_episode_steps=100)


def _evals(run: Path) -> list[tuple[int, float]]:
    with (run / "metrics.csv").open() as f:
        return [(int(r["step"]), float(r["eval_mean"])) for r in csv.DictReader(f) if r["kind"] == "eval"]


def _steps_of(save: Path) -> int:
    return json.loads((save / "config.json").read_text())["num_timesteps"]


def test_a_run_that_dies_after_a_new_best_keeps_its_record_of_it(tmp_path: Path) -> None:
    CrashingMaze.first = None
    spec = RunSpec(
        agent="q-learning", env="CrashingMaze-v0", env_kwargs={"slip": 0.1, "crash_at": 5500},
        hyperparameters={"learning_rate": 0.1}, seed=0, timesteps=20_000, eval_every=500,
        checkpoint_every=3000, stop_when_solved=False,
    )  # fmt: skip
    run = tmp_path / "run"
    with pytest.raises(RuntimeError, match="simulator died"):
        start_run(spec, run, verbose=False)
    evals = _evals(run)
    best_step, best_mean = max(evals, key=lambda e: (e[1], -e[0]))  # the first of the highest
    assert best_step > 3000 and _steps_of(run / "checkpoint") == 3000  # a best since the last checkpoint
    assert _steps_of(run / "best") == best_step
    record = json.loads((run / "run.json").read_text())
    assert (record["best_step"], record["best_mean_return"]) == (best_step, best_mean)
    with (run / "metrics.csv").open() as f:  # its seconds are the checkpoint's, where a resume goes on from
        past = [float(r["seconds"]) for r in csv.DictReader(f) if int(r["step"]) > 3000]
    assert round(record["train_seconds"], 3) <= min(past)  # a best's record counted what a resume redoes

    CrashingMaze.first = None
    result = resume_run(run, 500, verbose=False)  # from step 3000: one evaluation, at 3500
    if _steps_of(run / "best") == best_step:  # kept unless the resumed run beat it
        assert (result["best_step"], result["best_mean_return"]) == (best_step, best_mean)
    else:
        assert result["best_mean_return"] > best_mean


def test_a_new_run_into_a_folder_with_only_best_names_best_not_a_resume(tmp_path: Path) -> None:
    """A run without checkpoints that dies after a best leaves best/ alone: a new run there was offered
    `--resume OUT`, which refuses (no model/ or checkpoint/): the two errors pointed at each other."""
    CrashingMaze.first = None
    spec = RunSpec(
        agent="q-learning", env="CrashingMaze-v0", env_kwargs={"crash_at": 1500}, seed=0, timesteps=5000,
        eval_every=500, checkpoint_every=0, stop_when_solved=False,
    )  # fmt: skip
    run = tmp_path / "run"
    with pytest.raises(RuntimeError, match="simulator died"):
        start_run(spec, run, verbose=False)
    assert (run / "best" / "config.json").is_file() and not (run / "checkpoint").exists()
    with pytest.raises(UsageError) as refused:
        start_run(spec, run, verbose=False)
    assert str(refused.value) == (
        f"{run} already exists and is not empty: choose a new --out (it has no model/ or checkpoint/ to "
        f"resume; its best/ is a save: --evaluate {run / 'best'})"
    )

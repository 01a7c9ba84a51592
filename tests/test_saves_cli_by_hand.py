"""Mutation testing by hand of saves, loads, config typing, run folders, locks, logs and jobs: each test
fails on one small bug in the library (named in its docstring) and passes on the code as it is."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401 - registers RobotMaze-v0
from agents import QLearning, load_agent, space_json
from agents.config import parse_value
from agents.tabular.td_control import TDConfig
from experiment import folder_lock
from experiment.cli import main
from experiment.inputs import UsageError
from experiment.jobs import call_job
from experiment.logs import MetricsLog
from experiment.results import report
from experiment.runs import RunSpec, resume_run, start_run

MAZE = "RobotMaze-v0"
LAKE = "FrozenLake-v1"


def damaged_save(tmp_path: Path, **fields: object) -> Path:
    """A small Q-learning save whose config.json has `fields` written over."""
    QLearning(MAZE, seed=900).learn(100).save(tmp_path / "q")
    path = tmp_path / "q" / "config.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), **fields}))
    return tmp_path / "q"


# ---- loads check before they trust (agents/saving.py, agents/space_json.py) ----------------------------


def test_a_negative_step_count_in_config_json_is_refused(tmp_path: Path) -> None:
    """Bug: check_config_fields no longer refuses num_timesteps < 0 (the agent loads at step -5)."""
    with pytest.raises(ValueError, match="config.json: num_timesteps is not a non-negative integer"):
        load_agent(damaged_save(tmp_path, num_timesteps=-5))


def test_an_env_id_that_is_not_text_is_refused_naming_the_field(tmp_path: Path) -> None:
    """Bug: check_config_fields no longer checks env_id's type (gym.make(5) fails, naming no field)."""
    with pytest.raises(ValueError, match="config.json: env_id is not a string or null"):
        load_agent(damaged_save(tmp_path, env_id=5))


def test_an_episodes_file_without_its_lengths_is_refused_by_name(tmp_path: Path) -> None:
    """Bug: load_npz ignores its `required` arrays, so a save missing one fails with a bare KeyError."""
    save = damaged_save(tmp_path)
    np.savez(save / "episodes.npz", returns=np.zeros(3))
    with pytest.raises(ValueError, match=r"episodes.npz lacks the array 'lengths'"):
        load_agent(save)


def test_a_discrete_space_that_starts_elsewhere_does_not_fit() -> None:
    """Bug: check_space_fits compares a Discrete's n but not its start (indices 1..4 taken for 0..3)."""
    saved = space_json.space_to_json(gym.spaces.Discrete(4))
    space_json.check_space_fits("observation", saved, gym.spaces.Discrete(4))
    with pytest.raises(ValueError, match=r"Discrete\(4\) does not fit the env's Discrete\(4, start=1\)"):
        space_json.check_space_fits("observation", saved, gym.spaces.Discrete(4, start=1))


def test_box_bounds_apart_by_more_than_float32_precision_do_not_fit() -> None:
    """Bug: _same's tolerance loosened (rtol 1e-6 -> 1e-3), so a Box of other bounds fits the save."""
    saved = space_json.space_to_json(gym.spaces.Box(-0.5, 0.5, (2,), np.float32))
    space_json.check_space_fits("action", saved, gym.spaces.Box(-0.5, 0.5, (2,), np.float64))
    with pytest.raises(ValueError, match="does not fit the env's Box"):
        space_json.check_space_fits("action", saved, gym.spaces.Box(-0.5, 0.5001, (2,), np.float32))


# ---- hyperparameters typed and refused (agents/config.py) ----------------------------------------------


def test_a_number_is_not_taken_for_a_true_or_false_hyperparameter() -> None:
    """Bug: _coerce takes an int for a bool field, so replay_expected=1 is kept as the int 1."""
    with pytest.raises(TypeError, match="replay_expected must be true or false, got 1"):
        QLearning(MAZE, replay_expected=1)


def test_a_fraction_for_an_integer_hyperparameter_is_refused_not_truncated() -> None:
    """Bug: _coerce truncates any float for an int field (epsilon_decay_steps=1.5 becomes 1)."""
    assert QLearning(MAZE, epsilon_decay_steps=2.0).hyperparameters["epsilon_decay_steps"] == 2
    with pytest.raises(TypeError, match="epsilon_decay_steps must be an integer, got 1.5"):
        QLearning(MAZE, epsilon_decay_steps=1.5)


def test_yes_and_no_are_read_as_true_and_false() -> None:
    """Bug: parse_value reads "yes" as false (it accepts the word, then maps it wrong)."""
    assert parse_value(TDConfig, "QLearning", "replay_expected", "yes") is True
    assert parse_value(TDConfig, "QLearning", "replay_expected", "No") is False


def test_null_clears_an_optional_hyperparameter() -> None:
    """Bug: parse_value reads only "none" as None, so `--set noise_std_final=null` is refused."""
    from agents import DDPG

    assert parse_value(DDPG.Config, "DDPG", "noise_std_final", "null") is None
    assert parse_value(DDPG.Config, "DDPG", "noise_std_final", "None") is None


def test_a_save_using_a_retired_hyperparameter_otherwise_is_refused(tmp_path: Path) -> None:
    """Bug: from_save drops a retired name whatever its value, so a save that trained otherwise loads."""
    from small_agents import build

    from agents import ActorCritic

    build("ActorCritic", seed=900).save(tmp_path / "ac")
    path = tmp_path / "ac" / "config.json"
    config = json.loads(path.read_text())
    for value in ("sync", "native"):
        config["hyperparameters"]["vectorization"] = value
        path.write_text(json.dumps(config))
        if value == "sync":  # the behaviour kept: it loads
            assert ActorCritic.load(tmp_path / "ac").num_timesteps == 0
    with pytest.raises(ValueError, match="uses vectorization, which this version no longer has"):
        ActorCritic.load(tmp_path / "ac")


def test_a_hyperparameter_added_since_old_saves_keeps_the_value_a_new_save_holds(tmp_path: Path) -> None:
    """Bug: from_save lets the added name's old-save default win over the value a save holds."""
    from agents import TabularActorCritic

    agent = TabularActorCritic(MAZE, seed=900, credit="inverse", inverse_credit_floor=0.25).learn(100)
    agent.save(tmp_path / "tac")
    assert TabularActorCritic.load(tmp_path / "tac").hyperparameters["inverse_credit_floor"] == 0.25


def test_a_sweep_that_set_both_a_length_and_its_per_state_share_is_not_refused_on_resume() -> None:
    """Bug: lengthening() lists X_per_state the user set too, so such a sweep's resume is refused."""
    from experiment.inputs import refuse_changed_meaning

    both = {"epsilon_decay_steps": 1000, "epsilon_decay_per_state": 10.0}
    refuse_changed_meaning("q-learning", MAZE, both)
    with pytest.raises(UsageError, match="its epsilon_decay_steps means something else since"):
        refuse_changed_meaning("q-learning", MAZE, {"epsilon_decay_steps": 1000})


def test_an_optimiser_slot_of_the_wrong_shape_is_refused_by_name(tmp_path: Path) -> None:
    """Bug: set_optimizer_arrays checks that a slot is there but not its shape (Keras's error, no name)."""
    from small_agents import build

    from agents import ActorCritic

    build("ActorCritic", seed=900).learn(20).save(tmp_path / "ac")
    path = tmp_path / "ac" / "optimizers.npz"
    arrays = dict(np.load(path))
    key = next(k for k, a in arrays.items() if k.startswith("critic/") and a.ndim == 2)
    arrays[key] = np.zeros((arrays[key].shape[0] + 1, arrays[key].shape[1]), arrays[key].dtype)
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match=f"optimizer state {key} is missing or has the wrong shape"):
        ActorCritic.load(tmp_path / "ac")


# ---- run folders (experiment/runs.py) ------------------------------------------------------------------


def lake_run(out: Path, timesteps: int = 300) -> dict:
    spec = RunSpec("q-learning", LAKE, seed=900, timesteps=timesteps, eval_every=0, checkpoint_every=100)
    spec.stop_when_solved, spec.episodes = False, 1
    return start_run(spec, out, verbose=False)


def test_resuming_a_runs_checkpoint_folder_appends_to_that_run(tmp_path: Path, monkeypatch) -> None:
    """Bug: run_folder_of knows model/ but not checkpoint/, so a resume of run/checkpoint starts a new run."""
    monkeypatch.chdir(tmp_path)
    run = tmp_path / "run"
    lake_run(run)
    result = resume_run(run / "checkpoint", 100, verbose=False)
    assert result["out"] == str(run) and result["num_timesteps"] == 400
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no runs/<new run> beside it


def test_a_mean_return_equal_to_the_threshold_is_solved() -> None:
    """Bug: report compares mean > threshold, so a run that reaches the threshold exactly is "not solved"."""
    env = gym.make(LAKE)
    assert env.spec.reward_threshold == 0.7
    agent = QLearning(env, seed=900)
    run = {"agent": "q-learning", "env": LAKE, "seed": 900}
    assert report(agent, run, Path("unused"), [0.7], env)["solved"] is True
    assert report(agent, run, Path("unused"), [0.69], env)["solved"] is False


# ---- one driver per folder (experiment/folder_lock.py) -------------------------------------------------


def test_a_driver_that_raises_lets_go_of_its_folder(tmp_path: Path) -> None:
    """Bug: holding() releases its lock only when the body succeeds: after an error the folder is held."""
    with pytest.raises(RuntimeError, match="training failed"), folder_lock.holding(tmp_path / "run"):
        raise RuntimeError("training failed")
    folder_lock.refuse_if_held(tmp_path / "run")  # no longer held: no UsageError
    with folder_lock.holding(tmp_path / "run"), pytest.raises(UsageError, match="in use by a live run"):
        folder_lock.refuse_if_held(tmp_path / "run")


# ---- metrics.csv (experiment/logs.py) ------------------------------------------------------------------


def test_a_reopened_metrics_log_keeps_the_running_mean_of_the_episodes_before(tmp_path: Path) -> None:
    """Bug: MetricsLog starts its running mean empty: a resumed run's first rows average too few episodes."""
    agent = QLearning(MAZE, seed=900).learn(3000)
    before = len(agent.episode_returns)
    assert before > 5
    log = MetricsLog(tmp_path, agent, clock=lambda: 0.0, window=5)
    agent.learn(1000, callback=log)
    log.close()
    with (tmp_path / "metrics.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    returns = agent.episode_returns
    assert [int(r["episode"]) for r in rows] == list(range(before + 1, len(returns) + 1))
    for row in rows[:3]:
        episode = int(row["episode"])
        assert row["running_mean"] == f"{np.mean(returns[episode - 5 : episode]):.6g}", episode


# ---- jobs (experiment/jobs.py) -------------------------------------------------------------------------


def test_a_job_that_calls_sys_exit_is_a_failure_not_a_dead_worker() -> None:
    """Bug: call_job catches Exception only: a job's sys.exit() ends its worker, retried as a death."""
    assert call_job("sys:exit", {}) == {"ok": False, "error": "SystemExit"}


# ---- train.py's refusals: exit code 2, one line on stderr (experiment/cli.py) ---------------------------


def test_a_negative_eval_or_checkpoint_interval_exits_2_with_one_line(tmp_path: Path, capsys) -> None:
    """Bug: _settings no longer refuses --eval-every -1 (or --checkpoint-every -1); the run trains on."""
    base = ["--agent", "q-learning", "--env", LAKE, "--timesteps", "100", "--no-progress"]
    for flag in ("--eval-every", "--checkpoint-every"):
        assert main([*base, flag, "-1", "--out", str(tmp_path / "out")]) == 2
        assert capsys.readouterr().err == f"train.py: error: {flag} must be >= 0, got -1\n"
        assert not (tmp_path / "out").exists()


def test_a_single_run_refuses_the_flags_only_a_sweep_reads(tmp_path: Path, capsys) -> None:
    """Bug: train_mode no longer refuses --workers/--retries without --seeds; the run ignores them."""
    base = ["--agent", "q-learning", "--env", LAKE, "--timesteps", "100", "--no-progress"]
    for flag, value in (("--workers", "2"), ("--retries", "1")):
        assert main([*base, flag, value, "--out", str(tmp_path / "out")]) == 2
        assert capsys.readouterr().err == f"train.py: error: {flag} goes only with --seeds\n"
        assert not (tmp_path / "out").exists()


LOUD_ENV = """
import gymnasium as gym


class Loud(gym.Env):
    def __init__(self):
        raise ValueError("this env needs a licence file:\\n  put it in ~/.loud/licence")


gym.register("LoudMultiline-v0", entry_point=Loud)
"""


def test_an_error_of_several_lines_is_printed_as_one(tmp_path: Path, monkeypatch, capsys) -> None:
    """Bug: main prints str(error) as it is, so a user env's two-line message spills onto two stderr lines."""
    (tmp_path / "loud_env_by_hand.py").write_text(LOUD_ENV)
    monkeypatch.syspath_prepend(str(tmp_path))
    args = ["--agent", "q-learning", "--env", "loud_env_by_hand:LoudMultiline-v0", "--timesteps", "10"]
    try:
        assert main([*args, "--no-progress", "--out", str(tmp_path / "out")]) == 2
    finally:  # later tests in this worker see neither the id nor the module
        gym.registry.pop("LoudMultiline-v0", None)
        sys.modules.pop("loud_env_by_hand", None)
    said = "train.py: error: this env needs a licence file: put it in ~/.loud/licence\n"
    assert capsys.readouterr().err == said


def test_a_box_bound_shorter_than_its_shape_is_refused_naming_the_field(tmp_path: Path) -> None:
    """A bound list cut short (all bounds equal, so the short forms agreed) failed inside zip() with Python's
    words, naming neither the file nor the field (found by this audit)."""
    from agents import ActorCritic

    agent = ActorCritic("CartPole-v1", seed=900, n_envs=1, n_steps=2)
    agent.save(tmp_path / "save")
    config = json.loads((tmp_path / "save" / "config.json").read_text())
    config["observation_space"]["low"] = config["observation_space"]["low"][:3]
    (tmp_path / "save" / "config.json").write_text(json.dumps(config))
    says = r"config.json: observation_space is not a saved Box space: its shape is \[4\], and its low has 3"
    with pytest.raises(ValueError, match=says):
        ActorCritic.load(tmp_path / "save")
    with pytest.raises(ValueError, match=says) as refused:  # load_agent named the file twice
        load_agent(tmp_path / "save")
    assert str(refused.value).count("config.json") == 1

"""train.py as a person runs it: subprocesses on tiny budgets; exit codes, JSON and run folders checked."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

pytestmark = pytest.mark.slow  # train.py in subprocesses

REPO = Path(__file__).resolve().parents[1]
KEYS = (
    "agent",
    "env",
    "seed",
    "num_timesteps",
    "mean_return",
    "std_return",
    "episodes",
    "train_seconds",
    "out",
)
COLUMNS = ("kind", "step", "episode", "return", "length", "running_mean", "eval_mean", "eval_std", "seconds")
MAZE = ["--agent", "q-learning", "--env", "RobotMaze-v0"]
TF_CHATTER = ("oneDNN", "absl::InitializeLog", "cpu_feature_guard", "Traceback")


def start(*args: str, cwd: Path) -> subprocess.Popen:
    env = {
        k: v for k, v in os.environ.items() if k != "TF_CPP_MIN_LOG_LEVEL"
    }  # train.py must quiet TF itself
    cmd = [sys.executable, str(REPO / "train.py"), *args]
    return subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(proc: subprocess.Popen) -> subprocess.CompletedProcess:
    out, err = proc.communicate(timeout=300)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return finish(start(*args, cwd=cwd))


def last_json(proc: subprocess.CompletedProcess) -> dict:
    assert proc.returncode == 0, proc.stderr
    assert not any(word in proc.stderr for word in TF_CHATTER), proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert all(k in result for k in KEYS), sorted(result)
    return result


def rows(folder: Path) -> list[dict[str, str]]:
    with (folder / "metrics.csv").open(newline="") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames) == COLUMNS
        return list(reader)


def check_png(path: Path) -> None:
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(path) as image:
        image.verify()
    with Image.open(path) as image:
        assert min(image.size) > 200


def event_bytes(folder: Path) -> bytes:
    files = sorted((folder / "tensorboard").glob("events.out.tfevents.*"))
    assert files, "no TensorBoard event file"
    return b"".join(f.read_bytes() for f in files)


def event_scalars(folder: Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar of the run's TensorBoard files, read back by TensorFlow: tag -> [(step, value)]."""
    import tensorflow as tf

    found: dict[str, list[tuple[int, float]]] = {}
    for path in sorted((folder / "tensorboard").glob("events.out.tfevents.*")):
        for event in tf.compat.v1.train.summary_iterator(str(path)):
            for value in event.summary.value:
                assert value.metadata.plugin_data.plugin_name in ("", "scalars")  # a chart in TensorBoard
                found.setdefault(value.tag, []).append((event.step, float(tf.make_ndarray(value.tensor))))
    return found


@pytest.fixture(scope="module")
def maze_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    """Q-learning on the default maze: enough steps to find the optimal route (return 93)."""
    tmp = tmp_path_factory.mktemp("maze")
    args = ["--timesteps", "6000", "--eval-every", "1000", "--checkpoint-every", "2500", "--episodes", "5"]
    # a constant step, no optimism: the preset is for the random family's 50k+ steps, this for 6,000 here
    quick = ["initial_value=0", "learning_rate_decay=0", "epsilon_decay_per_state=0", "epsilon_end=0.01"]
    args += [arg for kv in quick for arg in ("--set", kv)]
    proc = run(*MAZE, *args, "--out", str(tmp / "run"), "--json", cwd=tmp)
    return last_json(proc), tmp / "run"


def test_train_fills_the_run_folder(maze_run: tuple[dict, Path]) -> None:
    result, out = maze_run
    assert (result["agent"], result["env"], result["seed"], result["num_timesteps"]) == (
        "q-learning",
        "RobotMaze-v0",
        0,
        6000,
    )
    assert result["out"] == str(out) and result["episodes"] == 5
    assert result["mean_return"] == 93.0 and result["std_return"] == 0.0  # the optimum of the default map
    exact = result["exact"]  # value iteration's optimum at the start of the default map is 81.10057
    assert exact["optimal"] and exact["gap"] == 0 and exact["optimal_value"] == pytest.approx(81.10057)
    for save in ("model", "best", "checkpoint"):
        assert (out / save / "config.json").is_file() and (out / save / "tables.npz").is_file()
    assert json.loads((out / "checkpoint" / "config.json").read_text())["num_timesteps"] == 5000
    check_png(out / "learning_curve.png")
    check_png(out / "policy.png")
    table = rows(out)
    train = [r for r in table if r["kind"] == "train"]
    evals = [r for r in table if r["kind"] == "eval"]
    assert len(train) == result["train_episodes"] and [int(r["episode"]) for r in train] == list(
        range(1, len(train) + 1)
    )
    assert [int(r["step"]) for r in evals] == [1000, 2000, 3000, 4000, 5000, 6000]
    assert all(int(r["length"]) > 0 for r in train) and float(evals[-1]["eval_mean"]) == 93.0
    assert sum(int(r["length"]) for r in train) <= 6000
    scalars = event_scalars(out)  # the same numbers as metrics.csv, at the same steps
    assert scalars["episode/return"] == [(int(r["step"]), float(r["return"])) for r in train]
    assert scalars["episode/length"] == [(int(r["step"]), float(r["length"])) for r in train]
    assert scalars["eval/mean_return"] == [(int(r["step"]), float(r["eval_mean"])) for r in evals]
    epsilon = [value for _, value in scalars["train/epsilon"]]
    assert len(epsilon) == len(train) and epsilon == sorted(epsilon, reverse=True) and 0 < epsilon[-1] < 1


def test_resume_continues_from_the_newest_save_and_appends(
    maze_run: tuple[dict, Path], tmp_path: Path
) -> None:
    _, original = maze_run
    out = tmp_path / "run"
    shutil.copytree(original, out)
    before = rows(out)
    shutil.rmtree(out / "model")  # as if killed after the checkpoint at step 5000
    result = last_json(run("--resume", str(out), "--timesteps", "2000", "--json", cwd=tmp_path))
    assert result["num_timesteps"] == 7000 and result["out"] == str(out)
    after = rows(out)
    kept = [r for r in before if int(r["step"]) <= 5000]
    assert after[: len(kept)] == kept  # rows past the checkpoint were dropped, not duplicated
    assert len(after) > len(before)
    train = [r for r in after if r["kind"] == "train"]
    assert (
        [int(r["episode"]) for r in train]
        == list(range(1, len(train) + 1))
        == list(range(1, result["train_episodes"] + 1))
    )
    assert [int(r["step"]) for r in after if r["kind"] == "eval"][-2:] == [6000, 7000]
    assert len(list((out / "tensorboard").glob("events.out.tfevents.*"))) == 2


def test_find_save_prefers_the_newer_of_model_and_checkpoint(tmp_path: Path) -> None:
    from agents import QLearning
    from agents.saving import resolve_save

    agent = QLearning("FrozenLake-v1", seed=1)
    agent.learn(100)
    agent.save(tmp_path / "model")
    agent.learn(100)
    agent.save(tmp_path / "checkpoint")
    assert resolve_save(tmp_path) == tmp_path / "checkpoint"
    agent.save(tmp_path / "model")
    assert resolve_save(tmp_path) == tmp_path / "model"  # a tie goes to the final save
    assert resolve_save(tmp_path / "checkpoint") == tmp_path / "checkpoint"  # a bare save


def test_evaluate_prints_a_table_renders_and_writes_a_gif(
    maze_run: tuple[dict, Path], tmp_path: Path
) -> None:
    _, out = maze_run
    gif = tmp_path / "episode.gif"
    proc = run("--evaluate", str(out), "--episodes", "3", "--render", "--gif", str(gif), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert [line.split() for line in lines if line.split()[:1] in (["1"], ["2"], ["3"])] == [
        [str(i), "93.00"] for i in (1, 2, 3)
    ]
    assert "RobotMaze-v0: mean return 93.00 ± 0.00 over 3 episodes" in proc.stdout
    assert sum(line.count("R") for line in lines if set(line) <= set("SGMP.#R")) == 15  # start + 14 moves
    with Image.open(gif) as image:
        assert image.n_frames == 15
        image.seek(14)
        assert np.asarray(image.convert("RGB")).shape == (7 * 32, 7 * 32, 3)


def test_evaluate_json_on_a_bare_save(maze_run: tuple[dict, Path], tmp_path: Path) -> None:
    _, out = maze_run
    result = last_json(run("--evaluate", str(out / "best"), "--episodes", "2", "--json", cwd=tmp_path))
    assert (result["agent"], result["env"], result["episodes"], result["mean_return"]) == (
        "q-learning",
        "RobotMaze-v0",
        2,
        93.0,
    )
    assert result["out"] == str(out / "best")


def test_set_env_arguments_and_stop_when_solved(tmp_path: Path) -> None:
    args = ["--agent", "sarsa", "--env", "FrozenLake-v1", "--set", "env.is_slippery=false"]
    args += ["--set", "learning_rate=0.5", "--set", "epsilon_decay_steps=2000", "--timesteps", "5000"]
    args += ["--eval-every", "500", "--out", "run", "--json"]
    result = last_json(run(*args, cwd=tmp_path))
    assert result["hyperparameters"]["learning_rate"] == 0.5
    assert result["hyperparameters"]["epsilon_decay_steps"] == 2000
    assert result["solved"] is True and result["mean_return"] == 1.0 and result["reward_threshold"] == 0.7
    assert result["stopped_when_solved"] and result["num_timesteps"] < 5000
    assert (
        json.loads((tmp_path / "run" / "model" / "config.json").read_text())["env_kwargs"]["is_slippery"]
        is False
    )
    assert not (tmp_path / "run" / "policy.png").exists()  # a maze-only figure


def test_map_file(tmp_path: Path) -> None:
    (tmp_path / "tiny.map").write_text("S..\n.#.\n.PG\n")
    args = [*MAZE, "--map", "tiny.map", "--timesteps", "1500", "--out", "run", "--json"]
    result = last_json(run(*args, cwd=tmp_path))
    assert result["mean_return"] == 99.0  # down, down, right onto the power (+1), right to the goal (+100)
    saved = json.loads((tmp_path / "run" / "model" / "config.json").read_text())
    assert saved["env_kwargs"]["desc"] == ["S..", ".#.", ".PG"]
    check_png(tmp_path / "run" / "policy.png")


def test_actor_critic_on_cartpole_then_evaluate(tmp_path: Path) -> None:
    args = ["--timesteps", "3000", "--eval-every", "1000", "--eval-episodes", "3", "--episodes", "3"]
    for pin in (
        "actor_learning_rate=0.003",
        "critic_learning_rate=0.003",
        "n_envs=8",
        "n_steps=5",
        "gamma=0.99",
    ):
        args += ["--set", pin]  # the contract's names, pinned so a retuned preset cannot break this test
    result = last_json(run(*args, "--out", "run", "--json", cwd=tmp_path))  # the default agent and env
    assert (
        result["hyperparameters"]["n_envs"] == 8 and result["hyperparameters"]["actor_learning_rate"] == 0.003
    )
    assert (result["agent"], result["env"], result["num_timesteps"]) == ("actor-critic", "CartPole-v1", 3000)
    assert result["best_mean_return"] > 60  # a random policy lasts about 22 steps
    assert result["solved"] is (result["mean_return"] >= 475) and result["reward_threshold"] == 475
    out = tmp_path / "run"
    assert (out / "model" / "actor.keras").is_file() and (out / "best" / "critic.keras").is_file()
    assert len([r for r in rows(out) if r["kind"] == "eval"]) == 3
    events = event_bytes(out)
    for tag in (b"episode/return", b"train/actor_loss", b"train/critic_loss", b"train/entropy"):
        assert tag in events
    check_png(out / "learning_curve.png")
    again = last_json(run("--evaluate", "run", "--episodes", "3", "--json", cwd=tmp_path))
    assert again["num_timesteps"] == 3000 and again["returns"] == result["returns"]  # same seeds, same policy


def test_dqn_on_the_maze_draws_its_q_values(tmp_path: Path) -> None:
    args = ["--agent", "dqn", "--env", "RobotMaze-v0", "--timesteps", "1200", "--set", "learning_starts=200"]
    result = last_json(
        run(*args, "--eval-every", "600", "--episodes", "2", "--out", "run", "--json", cwd=tmp_path)
    )
    assert result["num_timesteps"] == 1200 and result["hyperparameters"]["learning_starts"] == 200
    out = tmp_path / "run"
    assert (out / "model" / "q_network.keras").is_file()
    assert b"train/epsilon" in event_bytes(out)
    check_png(out / "policy.png")


@pytest.fixture(scope="module")
def bad_runs(
    maze_run: tuple[dict, Path], tmp_path_factory: pytest.TempPathFactory
) -> dict[str, subprocess.CompletedProcess]:
    """Every bad input at once: started together, they share the two cores while each imports its modules."""
    _, save = maze_run
    tmp = tmp_path_factory.mktemp("bad")
    (tmp / "empty").mkdir()
    (tmp / "ragged.map").write_text("S..\n.G\n")
    corrupt = tmp / "corrupt"
    shutil.copytree(save / "model", corrupt)
    (corrupt / "tables.npz").write_bytes(b"not a zip file")
    cases = {
        "unknown agent": ["--agent", "a2c"],
        "unknown env": ["--env", "CartPol-v1"],
        "unknown key": [*MAZE, "--set", "learning_rat=0.1"],
        "wrong type": [*MAZE, "--set", "epsilon_decay_steps=1.5"],
        "out of range": [*MAZE, "--set", "gamma=2"],
        "not KEY=VALUE": [*MAZE, "--set", "gamma"],
        "bad map": [*MAZE, "--map", str(tmp / "ragged.map")],
        "missing folder": ["--evaluate", str(tmp / "nowhere")],
        "no save": ["--resume", str(tmp / "empty"), "--timesteps", "10"],
        "corrupt save": ["--evaluate", str(corrupt)],
        "save does not fit": ["--evaluate", str(save), "--env", "FrozenLake-v1"],
        "spaces": ["--agent", "q-learning", "--env", "CartPole-v1"],
        "zero timesteps": [*MAZE, "--timesteps", "0"],
        "negative timesteps": ["--resume", str(save), "--timesteps", "-5"],
        "argparse": ["--timesteps", "many"],
    }
    procs = {name: start(*args, cwd=tmp) for name, args in cases.items()}
    return {name: finish(proc) for name, proc in procs.items()}


@pytest.mark.parametrize(
    ("case", "says"),
    [
        ("unknown agent", "choose from actor-critic, dqn, q-learning"),
        ("unknown env", "did you mean 'CartPole-v1'?"),
        ("unknown key", "unknown hyperparameter 'learning_rat'"),
        ("wrong type", "epsilon_decay_steps='1.5' is not a valid int"),
        ("out of range", "gamma must be in [0, 1]"),
        ("not KEY=VALUE", "--set takes KEY=VALUE"),
        ("bad map", "ragged map"),
        ("missing folder", "the folder does not exist"),
        ("no save", "config.json is missing"),
        ("corrupt save", "tables.npz is corrupt"),
        ("save does not fit", "does not fit the env's Discrete(16)"),
        ("spaces", "needs a Discrete observation space"),
        ("zero timesteps", "--timesteps must be a positive integer, got 0"),
        ("negative timesteps", "--timesteps must be a positive integer, got -5"),
        ("argparse", "invalid integer value: 'many'"),
    ],
)
def test_bad_input_exits_2_with_one_line(bad_runs: dict, case: str, says: str) -> None:
    proc = bad_runs[case]
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("train.py: error: "), proc.stderr
    assert says in lines[0]
    assert "Traceback" not in proc.stderr and proc.stdout == ""


def test_a_torn_metrics_row_is_dropped_on_resume(tmp_path: Path) -> None:
    """A crash mid-write can leave half a row; resuming keeps only whole rows up to the loaded step."""
    out = tmp_path / "run"
    assert run(*MAZE, "--timesteps", "2000", "--out", str(out), "--no-progress", cwd=tmp_path).returncode == 0
    whole = rows(out)
    with (out / "metrics.csv").open("a") as f:
        f.write("train,3")
    assert run("--resume", str(out), "--timesteps", "500", "--no-progress", cwd=tmp_path).returncode == 0
    after = rows(out)
    assert after[: len(whole)] == whole
    assert all(r["seconds"] for r in after) and len(after) > len(whole)

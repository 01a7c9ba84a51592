"""Deep agents under damage: broken and hostile saves, saves for other envs, NaNs, resuming, and the CLI.

The tabular cases and the SIGKILL-during-save loop are in test_saving.py; this file is about ActorCritic and
DQN, whose saves hold Keras files, optimiser state and (DQN) a replay buffer. What a sound load restores
(case 5) is in test_load_restores.py.
"""

from __future__ import annotations

import csv
import inspect
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import keras
import numpy as np
import pytest
from small_agents import build

from agents import DQN, ActorCritic, load_agent

ROOT = Path(__file__).resolve().parent.parent
TRAIN = str(ROOT / "train.py")
OTHER_SPACES = r"observation space Box\(\[-4.8, -inf, .*shape=\(4,\)\) does not fit the env's Box\(.*\(6,\)\)"


@pytest.fixture(scope="module")
def saves(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A CartPole save of each deep agent, made once; tests damage copies of them."""
    tmp = tmp_path_factory.mktemp("saves")
    for name, steps in (("ActorCritic", 200), ("DQN", 300)):
        build(name).learn(steps).save(tmp / name)
    return {"ActorCritic": tmp / "ActorCritic", "DQN": tmp / "DQN"}


def hostile_actor_save(source: Path, folder: Path, marker: Path) -> Path:
    """A copy of an ActorCritic CartPole save whose actor.keras runs code that creates `marker`.

    The path is baked into the lambda's code: Keras would store a default argument as a JSON list, which
    even its unsafe loader cannot turn back into a function, and the demonstration below needs that to work.
    """
    touch = eval(f"lambda x: (__import__('pathlib').Path({str(marker)!r}).touch(), x)[1]")
    inputs = keras.Input((4,), name="obs")
    logits = keras.layers.Dense(2, name="logits")(keras.layers.Lambda(touch)(inputs))
    shutil.copytree(source, folder)
    keras.Model(inputs, logits, name="actor").save(folder / "actor.keras")
    assert marker.exists(), "Keras ran the function while building: the marker shows it is live"
    marker.unlink()
    return folder


# ---- 1. damaged files ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("agent", "file", "damage"),
    [
        ("ActorCritic", "actor.keras", "truncate"),
        ("ActorCritic", "critic.keras", "truncate"),
        ("ActorCritic", "critic.keras", "missing"),
        ("ActorCritic", "optimizers.npz", "truncate"),
        ("ActorCritic", "optimizers.npz", "garbage"),
        ("ActorCritic", "state.npz", "truncate"),
        ("DQN", "q_network.keras", "truncate"),
        ("DQN", "q_network.keras", "missing"),
        ("DQN", "optimizers.npz", "truncate"),
        ("DQN", "replay.npz", "truncate"),
        ("DQN", "replay.npz", "garbage"),
        ("DQN", "targets.npz", "truncate"),
    ],
)
def test_a_damaged_file_is_refused_by_name(saves, tmp_path, agent: str, file: str, damage: str) -> None:
    folder = shutil.copytree(saves[agent], tmp_path / "s")
    path = folder / file
    if damage == "truncate":
        data = path.read_bytes()
        path.write_bytes(data[: min(300, len(data) // 2)])
    elif damage == "garbage":
        path.write_bytes(np.random.default_rng(0).bytes(2000))
    else:
        path.unlink()
    with pytest.raises(ValueError, match=re.escape(str(path))):
        load_agent(folder)


# ---- 2. a hostile Keras file ---------------------------------------------------------------------------


def test_a_lambda_layer_in_a_save_is_refused_and_never_run(saves, tmp_path) -> None:
    marker = tmp_path / "ran"
    folder = hostile_actor_save(saves["ActorCritic"], tmp_path / "hostile", marker)
    with pytest.raises(ValueError, match=r"actor\.keras cannot be loaded as a Keras model: .*Lambda"):
        load_agent(folder)
    assert not marker.exists()
    with pytest.raises(ValueError, match="Lambda"):  # the refusal is Keras' own safe mode
        keras.saving.load_model(folder / "actor.keras", safe_mode=True)
    assert not marker.exists()
    keras.saving.load_model(folder / "actor.keras", safe_mode=False)
    assert marker.exists(), "with safe mode off the stored code does run: the file really is hostile"


# ---- 3. a save for other spaces ------------------------------------------------------------------------


class CartPoleObservationsThreeActions(gym.Env):
    observation_space = gym.make("CartPole-v1").observation_space
    action_space = gym.spaces.Discrete(3)


@pytest.mark.parametrize("agent", ["ActorCritic", "DQN"])
@pytest.mark.parametrize(
    ("env", "says"),
    [
        ("Acrobot-v1", OTHER_SPACES),
        ("three actions", r"action space Discrete\(2\) does not fit the env's Discrete\(3\)"),
    ],
)
def test_a_save_onto_other_spaces_is_refused(saves, agent: str, env: str, says: str) -> None:
    target = CartPoleObservationsThreeActions() if env == "three actions" else env
    with pytest.raises(ValueError, match=says):
        load_agent(saves[agent], env=target)
    with pytest.raises(ValueError, match=says):
        {"ActorCritic": ActorCritic, "DQN": DQN}[agent].load(saves[agent], env=target)


# ---- 4. NaNs ------------------------------------------------------------------------------------------


class NaNAt(gym.Env):
    """Box(2) observations; env step number `at` (1-based, every episode) returns a NaN `what`."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, what: str, at: int = 3) -> None:
        self.what, self.at = what, at

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(2, np.float32), {}

    def step(self, action):
        self.t += 1
        bad = self.t == self.at
        obs = np.full(2, np.nan if bad and self.what == "observation" else 0.5, np.float32)
        reward = np.nan if bad and self.what == "reward" else 1.0
        return obs, reward, False, self.t == 10, {}


@pytest.mark.parametrize(
    ("agent", "network", "says"),
    [
        ("ActorCritic", "actor", "non-finite actor_loss at step 10: training stopped"),  # the first update
        ("ActorCritic", "critic", "non-finite critic_loss at step 10: training stopped"),
        # the first block; which quantity shows the NaN first depends on the CPU's kernels: a fused
        # MatMul+ReLU can turn NaN weights into a finite loss (then the weights' norm names it)
        ("DQN", "q_network", "non-finite (loss|weight_norm) at step 110: training stopped"),
    ],
)
def test_a_nan_weight_stops_training_naming_step_and_quantity(agent: str, network: str, says: str) -> None:
    learner = build(agent)
    weight = getattr(learner, network).weights[0]
    weight.assign(np.full(weight.shape, np.nan))
    with pytest.raises(FloatingPointError, match=says):
        learner.learn(300)


def test_nan_from_the_env_is_refused_naming_the_step() -> None:
    """(ActorCritic's NaN reward and DQN's NaN observation are in their own test files.)"""
    with pytest.raises(FloatingPointError, match=r"non-finite observation from the env at step \d+"):
        build("ActorCritic", NaNAt("observation"), n_envs=1).learn(20)
    with pytest.raises(FloatingPointError, match="non-finite reward nan at step 2"):
        build("DQN", NaNAt("reward")).learn(20)


def test_a_nan_observation_and_a_nan_reward_of_one_env_step_name_the_same_step() -> None:
    said = {}
    for what in ("reward", "observation"):
        with pytest.raises(FloatingPointError) as error:
            build("ActorCritic", NaNAt(what), n_envs=1).learn(20)
        said[what] = re.search(r"at step (\d+)", str(error.value)).group(1)
    with pytest.raises(FloatingPointError, match="at step 2"):  # DQN: the step counter before that env step
        build("DQN", NaNAt("observation")).learn(20)
    assert said == {"reward": "2", "observation": "2"}


# ---- 6 and 7. train.py: exit status on bad saves and NaNs; a killed run resumed ----------------------

REGISTER = "gym.register('NaNReward-v0', entry_point=NaNAt, kwargs={'what': 'reward'})\n"
NAN_ENV = f"import gymnasium as gym\nimport numpy as np\n{inspect.getsource(NaNAt)}{REGISTER}"
"""The subprocess's prelude: the same NaN env class, registered as NaNReward-v0."""


def start(*args: str, cwd: Path, prelude: str = "", stdout: int = subprocess.PIPE) -> subprocess.Popen:
    """train.py as a user starts it (no TF_CPP_MIN_LOG_LEVEL: it must quiet TensorFlow itself)."""
    env = {k: v for k, v in os.environ.items() if k != "TF_CPP_MIN_LOG_LEVEL"}
    run = f"import runpy, sys; sys.argv = {[TRAIN, *args]!r}; runpy.run_path({TRAIN!r}, run_name='__main__')"
    cmd = [sys.executable, "-c", prelude + run] if prelude else [sys.executable, TRAIN, *args]
    return subprocess.Popen(cmd, cwd=cwd, env=env, stdout=stdout, stderr=subprocess.PIPE, text=True)


def finish(proc: subprocess.Popen) -> subprocess.CompletedProcess:
    out, err = proc.communicate(timeout=300)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def steps_of(save: Path) -> int:
    return int(json.loads((save / "config.json").read_text())["num_timesteps"])


def metrics(run: Path) -> list[dict[str, str]]:
    with (run / "metrics.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def kill_after(proc: subprocess.Popen, checkpoint: Path, steps: int) -> None:
    """SIGKILL `proc` once its checkpoint holds at least `steps` steps."""
    deadline = time.monotonic() + 180
    while not ((checkpoint / "config.json").is_file() and steps_of(checkpoint) >= steps):
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline, "no checkpoint in time"
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL


@pytest.fixture(scope="module")
def cli(saves, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The bad runs started together with a long DQN run, which is killed and then resumed meanwhile."""
    tmp = tmp_path_factory.mktemp("cli")
    truncated = shutil.copytree(saves["ActorCritic"], tmp / "truncated")
    (truncated / "actor.keras").write_bytes((truncated / "actor.keras").read_bytes()[:300])
    marker = tmp / "ran"
    hostile = hostile_actor_save(saves["ActorCritic"], tmp / "hostile", marker)
    nan = ["--env", "NaNReward-v0", "--timesteps", "200", "--no-progress"]
    cases = {
        "truncated actor": (["--evaluate", str(truncated), "--episodes", "1"], ""),
        "lambda actor": (["--evaluate", str(hostile), "--episodes", "1"], ""),
        "other spaces": (["--evaluate", str(saves["DQN"]), "--env", "Acrobot-v1"], ""),
        "nan reward actor-critic": ([*nan, "--out", str(tmp / "nan-ac")], NAN_ENV),
        # learning_starts below the budget: a budget within it is warned of (a second line, not this test's)
        "nan reward dqn": (
            [*nan, "--agent", "dqn", "--set", "learning_starts=100", "--out", str(tmp / "nan-dqn")],
            NAN_ENV,
        ),
    }
    bad = {name: start(*args, cwd=tmp, prelude=prelude) for name, (args, prelude) in cases.items()}
    run = tmp / "run"
    long_run = ["--agent", "dqn", "--timesteps", "200000", "--checkpoint-every", "1000", "--no-progress"]
    long_run += ["--set", "hidden=16", "--set", "buffer_size=5000", "--no-stop-when-solved"]
    kill_after(
        start(*long_run, "--out", str(run), cwd=tmp, stdout=subprocess.DEVNULL), run / "checkpoint", 2000
    )
    killed = {"steps": steps_of(run / "checkpoint"), "rows": metrics(run)}
    killed["episodes"] = np.load(run / "checkpoint" / "episodes.npz")["returns"].tolist()
    resume = ["--resume", str(run), "--timesteps", "1000", "--episodes", "2", "--no-progress", "--json"]
    resumed = finish(start(*resume, cwd=tmp))
    return {
        "bad": {k: finish(p) for k, p in bad.items()},
        "marker": marker,
        "run": run,
        "killed": killed,
        "resumed": resumed,
    }


@pytest.mark.slow
@pytest.mark.parametrize(
    ("case", "says"),
    [
        ("truncated actor", r"truncated/actor\.keras is not a \.keras archive \(a zip file\): it is trunc"),
        ("lambda actor", r"hostile/actor\.keras cannot be loaded as a Keras model: .*`Lambda` layer"),
        ("other spaces", OTHER_SPACES),
        ("nan reward actor-critic", r"non-finite reward from the env at step \d+: training stopped"),
        ("nan reward dqn", r"non-finite reward nan at step 2"),
    ],
)
def test_bad_saves_and_nans_exit_2_with_one_line(cli: dict, case: str, says: str) -> None:
    proc = cli["bad"][case]
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("train.py: error: "), proc.stderr
    assert re.search(says, lines[0]), lines[0]
    assert "Traceback" not in proc.stderr and proc.stdout == ""
    assert not cli["marker"].exists(), "the Lambda layer's code ran"


@pytest.mark.slow
def test_a_killed_run_resumes_from_its_checkpoint(cli: dict) -> None:
    """train.py: "a killed run resumes from its last checkpoint"; metrics.csv drops the rows past it."""
    killed, run = cli["killed"], cli["run"]
    proc = cli["resumed"]
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert killed["steps"] >= 2000 and killed["steps"] % 1000 == 0
    assert result["num_timesteps"] == killed["steps"] + 1000 == steps_of(run / "model")
    assert result["out"] == str(run)
    rows = metrics(run)
    kept = [r for r in killed["rows"] if int(r["step"]) <= killed["steps"]]
    assert rows[: len(kept)] == kept
    assert all(int(r["step"]) > killed["steps"] for r in rows[len(kept) :]) and len(rows) > len(kept)
    assert max(int(r["step"]) for r in rows) <= result["num_timesteps"]
    train = [r for r in rows if r["kind"] == "train"]
    assert [int(r["episode"]) for r in train] == list(range(1, result["train_episodes"] + 1))
    # The CSV's episodes are exactly the agent's: those of the checkpoint, then those trained after it.
    assert [float(r["return"]) for r in kept if r["kind"] == "train"] == killed["episodes"]
    final = np.load(run / "model" / "episodes.npz")["returns"].tolist()
    assert [float(r["return"]) for r in train] == final and final[: len(killed["episodes"])] == killed[
        "episodes"
    ]

"""train.py on a user's own env: gymnasium's `--env module:EnvId` imports the module that registers it.

The run, its resume and `--evaluate` all take the same string; a save asks for it when its env is not
registered in the evaluating process, and a module that cannot be imported, or registers no such env, is
refused in one line.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODULE = """import gymnasium as gym
gym.register("UserLake-v0", entry_point="gymnasium.envs.toy_text.frozen_lake:FrozenLakeEnv",
             kwargs={"map_name": "4x4", "is_slippery": False}, max_episode_steps=100)
"""


def train(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    return subprocess.run([sys.executable, "train.py", *args, "--no-progress"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)  # fmt: skip


def test_a_user_env_trains_resumes_and_evaluates_by_module_and_id(tmp_path: Path) -> None:
    (tmp_path / "userlake.py").write_text(MODULE)
    run = tmp_path / "run"
    env = ["--env", "userlake:UserLake-v0"]
    done = train(tmp_path, "--agent", "q-learning", *env, "--timesteps", "3000", "--out", str(run))
    assert done.returncode == 0, done.stderr
    assert "the greedy policy is optimal" in done.stdout  # the exact check ran on the user's env too
    assert json.loads((run / "run.json").read_text())["env"] == "userlake:UserLake-v0"
    resumed = train(tmp_path, "--resume", str(run), "--timesteps", "4000")
    assert resumed.returncode == 0, resumed.stderr
    evaluated = train(tmp_path, "--evaluate", str(run / "model"), *env)
    assert evaluated.returncode == 0 and "mean return 1.00" in evaluated.stdout, evaluated.stderr
    bare = train(tmp_path, "--evaluate", str(run / "model"))  # the save knows UserLake-v0, not its module
    assert bare.returncode == 2
    assert bare.stderr.strip().splitlines() == [
        "train.py: error: the save's env 'UserLake-v0' is not registered here: pass --env MODULE:UserLake-v0"
    ]


def test_a_module_that_cannot_register_the_env_is_refused_in_one_line(tmp_path: Path) -> None:
    for env, says in (("nosuchmodule:X-v0", "cannot import 'nosuchmodule'"),
                      ("json:X-v0", "importing 'json' registered no env 'X-v0'")):  # fmt: skip
        done = train(tmp_path, "--agent", "q-learning", "--env", env)
        assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
        assert says in done.stderr

"""Every preset is usable as shipped: its env exists, make_agent builds it, and it says what it gave.

And a Box2D env asked for without Box2D installed is answered with the line that installs it.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

from agents import make_agent, preset
from agents.registry import AGENTS, preset_envs

REPO = Path(__file__).resolve().parents[1]
PRESETS = [(name, env) for name in AGENTS for env in preset_envs(name)]


def test_the_suite_envs_have_presets():
    """Issue 15's rows: presets for classic control and Box2D, not only CartPole and the maze."""
    suite = ("Acrobot-v1", "LunarLander-v3", "MountainCar-v0")
    assert {*suite, "Pendulum-v1", "MountainCarContinuous-v0"} <= set(preset_envs("actor-critic"))
    assert set(suite) <= set(preset_envs("dqn"))


@pytest.mark.parametrize(("name", "env_id"), PRESETS, ids=[f"{n}-{e}" for n, e in PRESETS])
def test_every_preset_loads_for_its_env(name: str, env_id: str):
    import envs  # noqa: F401 - registers RobotMaze-v0

    assert env_id in gym.registry, f"{name}'s preset names an env gymnasium does not know: {env_id}"
    entry = preset(name, env_id)
    assert isinstance(entry.get("timesteps"), int) and entry["timesteps"] > 0
    assert isinstance(entry.get("result"), str) and entry["result"].strip()
    agent = make_agent(name, env_id, seed=0)
    for key, value in entry["hyperparameters"].items():
        assert agent.hyperparameters[key] == value, key


@pytest.mark.slow  # starts a process
def test_a_box2d_env_without_box2d_exits_2_with_the_install_line(tmp_path):
    # Box2D's import made to fail, as on a machine without the extra: gymnasium raises DependencyNotInstalled.
    prelude = (
        "import sys, runpy; sys.modules['Box2D'] = None; "
        f"sys.argv = ['train.py', '--env', 'LunarLander-v3', '--out', {str(tmp_path / 'run')!r}]; "
        f"runpy.run_path({str(REPO / 'train.py')!r}, run_name='__main__')"
    )
    proc = subprocess.run([sys.executable, "-c", prelude], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Box2D" in lines[0] and 'pip install -e ".[box2d]"' in lines[0]
    assert not (tmp_path / "run").exists()


def test_a_tabular_preset_budget_grows_with_the_map():
    """max(timesteps, timesteps_per_state x states): the budget the tabular reports were measured at."""
    import envs  # noqa: F401 - registers RobotMaze-v0
    from agents import preset_timesteps

    small = gym.make("RobotMaze-v0", random_map=[4, 4], map_seed=3)  # at most 4 x 4 x 2**3 = 128 states
    assert small.observation_space.n * 200 < 50_000
    for name in ("q-learning", "sarsa", "expected-sarsa", "tabular-actor-critic"):
        entry = preset(name, "RobotMaze-v0")
        assert preset_timesteps(entry, gym.make("RobotMaze-v0")) == 200 * 392  # the default maze: 392 states
        assert preset_timesteps(entry, small) == 50_000
    assert (
        preset_timesteps(preset("dqn", "CartPole-v1"), gym.make("CartPole-v1"))
        == preset("dqn", "CartPole-v1")["timesteps"]
    )  # a Box observation space: the fixed budget
    assert preset_timesteps({}, small) is None


def test_train_without_timesteps_trains_the_preset_budget_of_the_map(tmp_path):
    from experiment.runs import RunSpec, start_run

    spec = RunSpec("tabular-actor-critic", "RobotMaze-v0", eval_every=0, stop_when_solved=False, episodes=1)
    result = start_run(spec, tmp_path / "run", verbose=False)
    assert result["num_timesteps"] == 200 * 392
    assert result["mean_return"] == 93.0  # the default maze's optimum (tests/test_tabular.py)


@pytest.mark.parametrize("decay", [0, 1000])
def test_an_epsilon_decay_the_user_sets_is_that_length_on_a_preset(decay: int, tmp_path):
    """The RobotMaze presets lengthen epsilon's decay to 150 x states; a user's `epsilon_decay_steps` wins
    (the contract: linear over that many env steps, 0 keeps epsilon_start), by make_agent and train.py."""
    import envs  # noqa: F401 - registers RobotMaze-v0
    from experiment.runs import RunSpec, start_run

    overrides = {"epsilon_start": 0.5, "epsilon_end": 0.1, "epsilon_decay_steps": decay}
    agent = make_agent("q-learning", "RobotMaze-v0", seed=0, **overrides)
    assert agent.hyperparameters["epsilon_decay_per_state"] == 0.0
    agent.num_timesteps = 20_000
    assert agent.epsilon == pytest.approx(0.5 if decay == 0 else 0.1, abs=1e-12)
    both = make_agent("q-learning", "RobotMaze-v0", epsilon_decay_steps=decay, epsilon_decay_per_state=10.0)
    assert both.hyperparameters["epsilon_decay_per_state"] == 10.0  # set together: both as given
    spec = RunSpec(
        "q-learning", "RobotMaze-v0", hyperparameters=overrides, timesteps=10, eval_every=0, episodes=1
    )
    run = start_run(spec, tmp_path / "run", verbose=False)  # train.py's path
    assert run["hyperparameters"]["epsilon_decay_per_state"] == 0.0
    assert run["hyperparameters"]["epsilon_decay_steps"] == decay

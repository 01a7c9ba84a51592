"""A run stopped as solved is solved: on an env with a known model (FrozenLake, the maze) the stop is
confirmed by the greedy policy's exact expected return within the time limit, not by 20 sampled episodes
(found by a user's audit: on slippery FrozenLake five of eight seeds stopped with a mean of 0.75 over
the same 20 episodes, at a true success rate of 0.64 against the threshold 0.7)."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np

import envs
from agents import load_agent
from experiment.cli import main
from experiment.exact import greedy_episode_return


def test_the_horizon_return_counts_only_what_the_time_limit_lets_in() -> None:
    lake = gym.make("FrozenLake-v1", is_slippery=False)  # the goal is 6 moves from the start
    _, _, policy = envs.solve(lake, gamma=0.99)
    start = envs.horizon_return(lake, policy, 100)[0]
    assert start == 1.0 and envs.horizon_return(lake, policy, 5)[0] == 0.0
    maze = gym.make("RobotMaze-v0")  # -1 a step: the return of the route, as an episode scores it
    _, _, policy = envs.solve(maze, gamma=0.99)
    (obs, _), episode, done = maze.reset(seed=0), 0.0, False
    first = obs
    while not done:
        obs, reward, terminated, truncated, _ = maze.step(int(policy[obs]))
        episode, done = episode + reward, terminated or truncated
    assert envs.horizon_return(maze, policy, 100)[first] == episode == 93.0


def test_a_slippery_frozenlake_run_stops_only_when_its_policy_reaches_the_threshold(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    args = ["--agent", "q-learning", "--env", "FrozenLake-v1", "--seed", "0", "--out", str(out)]
    assert main([*args, "--no-progress", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    with open(out / "run.json") as f:
        assert json.load(f)["stop_when_solved"]  # FrozenLake has a threshold: the default stops
    agent = load_agent(out / "model")
    exact = greedy_episode_return(agent, gym.make("FrozenLake-v1"))
    check = envs.horizon_return(gym.make("FrozenLake-v1"), np.asarray(agent.predict(np.arange(16))), 100)[0]
    assert exact == check
    stopped = agent.num_timesteps < 100_000
    assert not stopped or exact >= 0.7, (agent.num_timesteps, exact)
    assert result["stopped_when_solved"] == stopped and result["stop_value"] == (exact if stopped else None)


def test_a_stop_confirmed_by_the_model_gives_its_value_where_the_sampled_mean_falls_short(tmp_path, capsys):
    """Seed 0 stops at a policy worth 0.730 whose final 20 episodes score 0.65: the return line says both,
    not "not solved" beside "stopped at the first solved evaluation"."""
    out = tmp_path / "run"
    assert main(["--agent", "q-learning", "--env", "FrozenLake-v1", "--out", str(out), "--no-progress"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-3]
    assert "mean return 0.65" in line and "(not solved: threshold 0.7)" in line, line
    assert line.endswith(
        " - stopped when its greedy policy's exact expected return reached the threshold: 0.73"
    )


def test_the_stop_is_said_on_the_return_line_not_after_the_exact_check(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    lake = ["--agent", "q-learning", "--env", "FrozenLake-v1", "--set", "env.is_slippery=false"]
    assert main([*lake, "--seed", "900", "--out", str(out), "--no-progress"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()[-3:]
    stop = " - stopped when its greedy policy's exact expected return reached the threshold: 1"
    assert lines[0].startswith("FrozenLake-v1: mean return 1.00"), lines
    assert lines[0].endswith(f"(solved: threshold 0.7){stop}"), lines
    assert lines[1].startswith("exact check") and lines[2] == f"run folder: {out}"

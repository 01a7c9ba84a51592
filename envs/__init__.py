"""Environments of this project; importing the package registers `RobotMaze-v0` with gymnasium."""

from __future__ import annotations

import gymnasium

from envs.maze_generator import random_map
from envs.robot_maze import DEFAULT_MAP, RobotMazeEnv
from envs.solve import horizon_return, policy_evaluation, solve

__all__ = ["DEFAULT_MAP", "RobotMazeEnv", "horizon_return", "policy_evaluation", "random_map", "solve"]

# Guarded so a second import or importlib.reload does not re-register (gymnasium would warn).
if "RobotMaze-v0" not in gymnasium.registry:
    gymnasium.register(id="RobotMaze-v0", entry_point="envs.robot_maze:RobotMazeEnv", max_episode_steps=100)

"""What a run ends with, once model/ holds it: the final evaluation, the figures, and the JSON result
(`report`, which --evaluate prints too) with its summary line."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.evaluation import evaluate
from experiment import figures, maze_figures
from experiment.exact import exact_check, exact_line, stop_note


def threshold_of(env: gym.Env) -> float | None:
    spec = getattr(env, "spec", None)
    return None if spec is None or spec.reward_threshold is None else float(spec.reward_threshold)


def finish_run(
    agent: Any, out: Path, run: dict[str, Any], eval_env: gym.Env, *, seed: int, solved: bool,
    stop_value: float | None, verbose: bool,
) -> dict[str, Any]:  # fmt: skip
    """The final evaluation (episodes from `seed`), learning_curve.png (and the maze's policy.png) and the
    result. Ctrl-C here, with model/ already whole, exited 130 without a word: it now says what is kept."""
    try:
        returns = evaluate(agent, eval_env, run["episodes"], seed=seed)
        title = f"{type(agent).__name__} on {run['env']} (seed {run['seed']})"
        threshold = threshold_of(eval_env)
        figures.learning_curve(
            out / "metrics.csv", out / "learning_curve.png", title=title, threshold=threshold
        )
        if run["env"] == "RobotMaze-v0":
            maze_figures.policy_map(agent, eval_env, out / "policy.png")
        result = report(agent, run, out, returns, eval_env)
    except KeyboardInterrupt:
        print(
            f"\ninterrupted after training: {out / 'model'} holds all {agent.num_timesteps} steps, but its "
            f"final evaluation and figures were not made; evaluate it with: python train.py --evaluate {out}",
            file=sys.stderr,
        )
        raise
    result |= {"stopped_when_solved": solved, "stop_value": stop_value}
    if verbose:
        print(f"{summary_line(result)}\nrun folder: {out}")
    return result


def report(agent: Any, run: dict[str, Any], out: Path, returns: list[float], env: gym.Env) -> dict:
    """The JSON result of a run or an evaluation (`episodes`: how many episodes the mean is over; `exact`:
    the greedy policy against the optimum where `env` has a model, else None)."""
    mean = float(np.mean(returns))
    threshold = threshold_of(env)
    return {
        "agent": run["agent"],
        "env": run["env"],
        "seed": run["seed"],
        "num_timesteps": int(agent.num_timesteps),
        "mean_return": mean,
        "std_return": float(np.std(returns)),
        "episodes": len(returns),
        "train_seconds": round(float(run.get("train_seconds", 0.0)), 3),
        "out": str(out),
        "returns": [float(r) for r in returns],
        "train_episodes": len(agent.episode_returns),
        "reward_threshold": threshold,
        "solved": None if threshold is None else bool(mean >= threshold),
        "best_mean_return": run.get("best_mean_return"),
        "best_step": run.get("best_step"),
        "hyperparameters": agent.hyperparameters,
        "exact": exact_check(agent, env),
    }


def summary_line(result: dict[str, Any]) -> str:
    line = (
        f"{result['env']}: mean return {result['mean_return']:.2f} ± {result['std_return']:.2f} "
        f"over {result['episodes']} episodes after {result['num_timesteps']} steps"
    )
    if result["reward_threshold"] is not None:
        verdict = "solved" if result["solved"] else "not solved"
        line += f" ({verdict}: threshold {result['reward_threshold']:g})"
    line += stop_note(result.get("stop_value")) if result.get("stopped_when_solved") else ""
    return line + (f"\n{exact_line(result['exact'])}" if result.get("exact") else "")

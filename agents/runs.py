"""One training run as train.py makes it, for the command line and for scripts: a run folder, evaluations,
checkpoints, the best model, metrics and figures. `run_one` trains, `resume` continues, both return the
JSON result.

A run folder holds model/ (the final save), checkpoint/ (the latest periodic save), best/ (the best
evaluated save), run.json (the run's settings and progress), metrics.csv, tensorboard/,
learning_curve.png and, for RobotMaze-v0, policy.png.
"""

from __future__ import annotations

import difflib
import json
import os
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import envs  # noqa: F401 - registers RobotMaze-v0
from agents import config as cfg
from agents import plots, saving
from agents.base import read_config
from agents.evaluation import evaluate
from agents.monitor import Checks, Monitor, learn_with_checks, quiet_tensorflow
from agents.registry import AGENTS, agent_class, load_agent, preset

DEFAULT_TIMESTEPS = 100_000
"""Budget when neither --timesteps nor the agent's preset for the env gives one."""
EVAL_SEED, FINAL_SEED = 10_000, 20_000
"""Reset seeds of the periodic evaluations (the same episodes every time) and of the final one."""
TABULAR = ("QLearning", "Sarsa", "ExpectedSarsa", "TabularActorCritic")
"""Classes whose loading needs no TensorFlow."""
BAD_INPUT = (ValueError, TypeError, OSError, gym.error.Error, FloatingPointError)


class UsageError(ValueError):
    """Bad input found by this script itself."""


# ---- inputs -------------------------------------------------------------------------------------------


def check_env_id(env_id: str) -> None:
    """An unknown id is answered with the nearest registered one."""
    if env_id not in gym.registry:
        near = difflib.get_close_matches(env_id, list(gym.registry), n=1, cutoff=0.5)
        raise UsageError(f"unknown env {env_id!r}" + (f"; did you mean {near[0]!r}?" if near else ""))


def make_env(env_id: str, env_kwargs: dict[str, Any] | None = None, **extra: Any) -> gym.Env:
    check_env_id(env_id)
    return gym.make(env_id, **(env_kwargs or {}), **extra)


def split_sets(sets: list[str] | dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """`--set` pairs as (hyperparameters, env keyword arguments).

    `desc_file=PATH` reads a RobotMaze map (one row per line) into `desc`; `env.KEY=VALUE` is any other env
    argument, VALUE read as JSON or else as text. Hyperparameter values stay as given (typed later).
    """
    pairs = sets.items() if isinstance(sets, dict) else map(_split, sets)
    hyperparameters: dict[str, Any] = {}
    env_kwargs: dict[str, Any] = {}
    for key, value in pairs:
        if key == "desc_file":
            env_kwargs["desc"] = read_map(value)
        elif key.startswith("env."):
            env_kwargs[key[4:]] = _json_or_text(value) if isinstance(value, str) else value
        else:
            hyperparameters[key] = value
    return hyperparameters, env_kwargs


def typed(agent: str, hyperparameters: dict[str, Any]) -> dict[str, Any]:
    """Text values typed by the agent's Config (unknown names and bad values refused); others as they are."""
    cls = agent_class(agent)
    return {
        k: cfg.parse_value(cls.Config, cls.__name__, k, v) if isinstance(v, str) else v
        for k, v in hyperparameters.items()
    }


def _split(item: str) -> tuple[str, str]:
    key, sep, value = item.partition("=")
    if not sep or not key.strip():
        raise UsageError(f"--set takes KEY=VALUE, got {item!r}")
    return key.strip(), value.strip()


def _json_or_text(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def read_map(path: str | os.PathLike) -> list[str]:
    """A maze map file: one row per line; blank lines and trailing spaces ignored."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"no map file at {path}")
    return [row for row in (line.rstrip() for line in Path(path).read_text().splitlines()) if row]


def positive_count(flag: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise UsageError(f"{flag} must be a positive integer, got {value!r}")
    return value


# ---- run folders --------------------------------------------------------------------------------------


def find_save(folder: str | os.PathLike) -> Path:
    """The save in a bare save folder, or in a run folder the newer of model/ and checkpoint/."""
    return saving.resolve_save(folder)


def load_save(save: Path, env: gym.Env | None = None) -> Any:
    """load_agent, importing TensorFlow quietly first when the save holds a deep agent."""
    if read_config(save)["class"] not in TABULAR:
        quiet_tensorflow()
    return load_agent(save, env=env)


def run_folder_of(save: Path) -> Path | None:
    """The run folder whose model/ or checkpoint/ this is (best/ starts a run of its own when resumed)."""
    if (save / "run.json").is_file():
        return save
    if save.name in ("model", "checkpoint") and (save.parent / "run.json").is_file():
        return save.parent
    return None


def read_run(save: Path) -> dict[str, Any]:
    home = run_folder_of(save)
    return json.loads((home / "run.json").read_text()) if home else {}


def write_run(out: Path, run: dict[str, Any]) -> None:
    tmp = out / ".run.json.tmp"
    tmp.write_text(json.dumps(run, indent=2) + "\n")
    os.replace(tmp, out / "run.json")


def default_out(env: str, agent: str, seed: int | None) -> Path:
    return Path("runs") / f"{env}__{agent}__{seed}__{time.strftime('%Y%m%d-%H%M%S')}"


def name_of(agent: Any) -> str:
    return next(name for name, (_, cls) in AGENTS.items() if cls == type(agent).__name__)


def threshold_of(env: gym.Env) -> float | None:
    spec = getattr(env, "spec", None)
    return None if spec is None or spec.reward_threshold is None else float(spec.reward_threshold)


# ---- training -----------------------------------------------------------------------------------------


def run_one(
    agent: str = "actor-critic",
    env: str = "CartPole-v1",
    *,
    timesteps: int | None = None,
    seed: int | None = 0,
    out: str | os.PathLike | None = None,
    sets: list[str] | dict[str, Any] | None = None,
    eval_every: int | None = None,
    eval_episodes: int = 10,
    checkpoint_every: int | None = None,
    stop_when_solved: bool | None = None,
    episodes: int = 20,
    progress: bool = False,
    verbose: bool = True,
) -> dict[str, Any]:
    """One training run into a new run folder; returns the JSON result (see `report`).

    `sets` are `--set` pairs (text is typed by the agent's Config), applied over the preset. `eval_every`
    defaults to a tenth of the budget and `checkpoint_every` to `eval_every` (0 turns either off);
    `stop_when_solved` defaults to on when the env has a reward threshold.
    """
    check_env_id(env)
    if agent in AGENTS and AGENTS[agent][1] not in TABULAR:
        quiet_tensorflow()  # before the agent's module imports it with its start-up notices
    cls = agent_class(agent)
    hyperparameters, env_kwargs = split_sets(sets or {})
    hyperparameters = {**preset(agent, env)["hyperparameters"], **typed(agent, hyperparameters)}
    timesteps = positive_count(
        "--timesteps",
        preset(agent, env).get("timesteps", DEFAULT_TIMESTEPS) if timesteps is None else timesteps,
    )
    positive_count("--eval-episodes", eval_episodes)
    out = Path(out) if out is not None else default_out(env, agent, seed)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UsageError(f"{out} already exists and is not empty: choose a new --out, or --resume {out}")
    learner = cls(make_env(env, env_kwargs), seed=seed, **hyperparameters)
    every = max(1, timesteps // 10) if eval_every is None else eval_every
    if stop_when_solved is None:
        stop_when_solved = threshold_of(learner.env) is not None
    run = {
        "agent": agent,
        "env": env,
        "env_kwargs": env_kwargs,
        "seed": seed,
        "eval_every": every,
        "eval_episodes": eval_episodes,
        "checkpoint_every": every if checkpoint_every is None else checkpoint_every,
        "stop_when_solved": stop_when_solved,
        "train_seconds": 0.0,
        "best_mean_return": None,
        "best_step": None,
    }
    out.mkdir(parents=True, exist_ok=True)
    return train(learner, out, run, timesteps, episodes=episodes, progress=progress, verbose=verbose)


def resume(
    folder: str | os.PathLike,
    timesteps: int,
    *,
    out: str | os.PathLike | None = None,
    episodes: int = 20,
    progress: bool = False,
    verbose: bool = True,
    **settings: Any,
) -> dict[str, Any]:
    """Train `timesteps` more steps from the newest save in `folder`, appending to its run folder.

    A bare save starts a new run folder (`out`). `settings` (eval_every, eval_episodes, checkpoint_every,
    stop_when_solved; None keeps the run's) override the run's.
    """
    positive_count("--timesteps", timesteps)
    save = find_save(folder)
    learner = load_save(save)
    config = read_config(save)
    run = read_run(save)
    home = run_folder_of(save)
    if home is None:  # a bare save: start a run folder for it
        run = dict(agent=name_of(learner), env=config.get("env_id"), env_kwargs=config.get("env_kwargs", {}))
        run.update(seed=learner.seed, eval_every=max(1, timesteps // 10), eval_episodes=10)
        run.update(stop_when_solved=threshold_of(learner.env) is not None, train_seconds=0.0)
        run.update(checkpoint_every=run["eval_every"], best_mean_return=None, best_step=None)
        home = Path(out) if out is not None else default_out(run["env"], run["agent"], run["seed"])
    elif out is not None and Path(out).resolve() != home.resolve():
        raise UsageError(f"--out cannot move the run in {home}: resume appends to its own run folder")
    run.update({k: v for k, v in settings.items() if v is not None})
    home.mkdir(parents=True, exist_ok=True)
    if verbose:
        print(f"resuming {save} at step {learner.num_timesteps}")
    return train(learner, home, run, timesteps, episodes=episodes, progress=progress, verbose=verbose)


def train(agent: Any, out: Path, run: dict[str, Any], timesteps: int, **options: Any) -> dict[str, Any]:
    """Learn with evaluations and checkpoints (run.json kept current), then save, evaluate, draw, report."""
    eval_env = make_env(run["env"], run["env_kwargs"])
    threshold = threshold_of(eval_env)
    checks = Checks(
        **{
            k: run[k]
            for k in ("eval_every", "eval_episodes", "checkpoint_every", "best_mean_return", "best_step")
        },
        eval_env=eval_env,
        eval_seed=EVAL_SEED,
        stop_at=threshold if run["stop_when_solved"] else None,
        confirm_episodes=options["episodes"],  # the final evaluation's episodes: a stop is a solved report
        confirm_seed=FINAL_SEED,
    )
    kw = dict(total_timesteps=timesteps, progress=options["progress"], seconds_offset=run["train_seconds"])
    with Monitor(out, agent, **kw) as monitor:

        def keep_run() -> None:
            run.update(train_seconds=monitor.seconds, best_mean_return=checks.best_mean_return)
            run.update(best_step=checks.best_step)
            write_run(out, run)

        solved = learn_with_checks(agent, timesteps, monitor, checks, on_checkpoint=keep_run)
        agent.save(out / "model")
        keep_run()
    returns = evaluate(agent, eval_env, options["episodes"], seed=FINAL_SEED)
    title = f"{type(agent).__name__} on {run['env']} (seed {run['seed']})"
    plots.learning_curve(out / "metrics.csv", out / "learning_curve.png", title=title, threshold=threshold)
    if run["env"] == "RobotMaze-v0":
        plots.policy_map(agent, eval_env, out / "policy.png")
    result = {**report(agent, run, out, returns, threshold), "stopped_when_solved": solved}
    if options["verbose"]:
        print(summary_line(result) + (" - stopped at the first solved evaluation" if solved else ""))
        print(f"run folder: {out}")
    return result


def report(agent: Any, run: dict[str, Any], out: Path, returns: list[float], threshold: float | None) -> dict:
    """The JSON result of a run or an evaluation (`episodes`: how many episodes the mean is over)."""
    mean = float(np.mean(returns))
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
    }


def summary_line(result: dict[str, Any]) -> str:
    line = (
        f"{result['env']}: mean return {result['mean_return']:.2f} ± {result['std_return']:.2f} "
        f"over {result['episodes']} episodes after {result['num_timesteps']} steps"
    )
    if result["reward_threshold"] is not None:
        verdict = "solved" if result["solved"] else "not solved"
        line += f" ({verdict}: threshold {result['reward_threshold']:g})"
    return line

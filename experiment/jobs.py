"""What a backend runs: a `Job` names a function by "module:function" so any worker (a spawned process, a
Ray actor on another machine) can import it from the shipped code; `call_job` runs one in this process.

A run folder is finished when its `result.json` exists: the job writes it last and atomically, so a folder
left by a killed run (or a sweep killed half-way) never looks finished. `read_result` is what a sweep's
`--resume` asks of every folder.
"""

from __future__ import annotations

import importlib
import json
import os
import shutil
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents import saving

RESULT_FILE = "result.json"
TF_THREADS = {"TF_NUM_INTRAOP_THREADS": "1", "TF_NUM_INTEROP_THREADS": "1"}
"""Every worker's TensorFlow threads: one op at a time, so every backend computes the same floats."""
EVAL_SEED = 20_000
"""Reset seed of the final evaluation's episode 0 (episode i: EVAL_SEED + i), apart from training seeds."""


@dataclass
class Job:
    """One run: `fn(**kwargs, out=<where the worker writes>)`; its folder ends up at `out` on the driver."""

    fn: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    out: str | None = None


def resolve(fn: str) -> Callable[..., dict[str, Any]]:
    module, sep, name = fn.partition(":")
    if not sep or not module or not name:
        raise ValueError(f"job function {fn!r}: use 'module:function'")
    return getattr(importlib.import_module(module), name)


def one_line(error: BaseException) -> str:
    """The exception's last line, "TypeError: QLearning: unknown hyperparameter 'x'", as a sweep shows it."""
    return traceback.format_exception_only(type(error), error)[-1].strip().splitlines()[0]


def call_job(fn: str, kwargs: dict[str, Any]) -> dict[str, Any]:
    """Run one job here. Its own exception (bad input, NaN) becomes {"ok": False, "error": ...}: retrying
    the same inputs would fail the same way, so the backend must not mistake it for a dead worker."""
    try:
        result = resolve(fn)(**kwargs)
        if not isinstance(result, dict):
            raise TypeError(f"{fn} returned a {type(result).__name__}, not a dict")
        return {"ok": True, **result}
    except (Exception, SystemExit) as e:  # SystemExit too: a job's sys.exit is its failure, not a crash
        return {"ok": False, "error": one_line(e)}


def job_kwargs(job: Job, out: str | os.PathLike | None) -> dict[str, Any]:
    """The job's keyword arguments with "out" set to where this worker writes (when the job has a folder)."""
    return job.kwargs if job.out is None else {**job.kwargs, "out": str(out)}


def finished(job: Job, result: dict[str, Any], attempts: int) -> dict[str, Any]:
    """The result as run_many reports it: the folder named where it is on the driver, the attempts counted."""
    if result["ok"] and job.out is not None and "out" in result:
        result = {**result, "out": job.out}
    return {**result, "attempts": attempts}


def death(how: str, attempts: int) -> dict[str, Any]:
    return {"ok": False, "error": f"worker died ({how}) on each of {attempts} attempts; not retried further"}


# ---- finished or not ------------------------------------------------------------------------------------


def write_result(folder: str | os.PathLike, result: dict[str, Any]) -> None:
    """The folder's last write: atomic (temp file, then rename), so it exists whole or not at all."""
    saving.write_json(Path(folder) / RESULT_FILE, result, allow_nan=True)


def read_result(folder: str | os.PathLike) -> dict[str, Any] | None:
    """A finished run's result, or None for a folder that is missing or partial."""
    path = Path(folder) / RESULT_FILE
    try:
        result = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return result if isinstance(result, dict) else None


def is_finished(folder: str | os.PathLike) -> bool:
    return read_result(folder) is not None


def clear_unfinished(folder: str | os.PathLike) -> bool:
    """Remove a partial run folder so its redo starts from nothing; True if something was removed."""
    folder = Path(folder)
    if not folder.exists() or is_finished(folder):
        return False
    shutil.rmtree(folder) if folder.is_dir() else folder.unlink()
    return True


# ---- the job a sweep runs ---------------------------------------------------------------------------------


def train_job(
    agent: str,
    env: str,
    seed: int,
    timesteps: int,
    out: str,
    hyperparameters: dict[str, Any] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    eval_episodes: int = 10,
) -> dict[str, Any]:
    """Train `agent` on `env` with `seed`, save it to out/model, evaluate it greedily, write out/result.json.

    Only the public API: what a user's own script would do, so a sweep's run is an ordinary run.
    """
    import gymnasium as gym

    import envs  # noqa: F401 - registers RobotMaze-v0
    from agents import agent_class, evaluate, make_agent

    agent_class(agent)  # imports its module (TensorFlow for a deep agent) before the clock starts
    start = time.perf_counter()
    model = make_agent(agent, gym.make(env, **(env_kwargs or {})), seed=seed, **(hyperparameters or {}))
    model.learn(timesteps)
    train_seconds = time.perf_counter() - start
    returns = evaluate(model, gym.make(env, **(env_kwargs or {})), eval_episodes, seed=EVAL_SEED)
    folder = Path(out)
    model.save(folder / "model")
    (folder / "episode_returns.csv").write_text("".join(f"{float(r)!r}\n" for r in model.episode_returns))
    mean = float(sum(returns) / len(returns))
    result = {
        "agent": agent,
        "env": env,
        "seed": seed,
        "num_timesteps": model.num_timesteps,
        "mean_return": mean,
        "std_return": (sum((r - mean) ** 2 for r in returns) / len(returns)) ** 0.5,
        "eval_returns": [float(r) for r in returns],
        "episodes": len(model.episode_returns),
        "hyperparameters": model.hyperparameters,
        "train_seconds": train_seconds,
    }
    write_result(folder, result)
    return {**result, "out": str(folder)}

"""One training run as train.py makes it: a run folder, evaluations, checkpoints, the best model, metrics and
figures. `start_run` trains a new run, `resume_run` continues one; both return the JSON result.

A run folder holds model/ (the final save), checkpoint/ (the latest periodic save), best/ (the best evaluated
save), run.json (the run's settings and progress), metrics.csv, tensorboard/, learning_curve.png and, for
RobotMaze-v0, policy.png."""

from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym

from agents import config as cfg
from agents import registry, saving
from agents.base import read_config
from agents.registry import CLASSES, agent_name, is_tabular, load_agent, preset, preset_timesteps
from experiment import folder_lock
from experiment.inputs import UsageError, check_env_id, make_env, positive_count
from experiment.quiet import quiet_agent_class, quiet_tensorflow
from experiment.results import finish_run, threshold_of
from experiment.training import Checks, Session, learn_with_checks

DEFAULT_TIMESTEPS = 100_000
"""Budget when neither the run nor the agent's preset for the env gives one."""
EVAL_SEED, FINAL_SEED = 10_000, 20_000
"""Reset seeds of the periodic evaluations (the same episodes every time) and of the final one."""


@dataclass
class RunSpec:
    """Everything that decides a run; run.json keeps it (flat, with the run's progress beside it)."""

    agent: str = "actor-critic"
    env: str = "CartPole-v1"
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    hyperparameters: dict[str, Any] = field(default_factory=dict)
    """The run's own values, applied over the agent's preset for the env."""
    seed: int | None = 0
    timesteps: int | None = None
    """None: the preset's budget, else DEFAULT_TIMESTEPS."""
    eval_every: int | None = None
    """None: a tenth of the budget; 0: never."""
    eval_episodes: int = 10
    checkpoint_every: int | None = None
    """None: eval_every; 0: never."""
    stop_when_solved: bool | None = None
    """None: on when the env has a reward threshold."""
    episodes: int = 20
    """Episodes of the final evaluation."""

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RunSpec:
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


# ---- run folders --------------------------------------------------------------------------------------


def default_out(env: str, agent: str, seed: Any) -> Path:
    return Path("runs") / f"{env}__{agent}__{seed}__{time.strftime('%Y%m%d-%H%M%S')}"


def load_save(save: Path, env: gym.Env | None = None) -> Any:
    """load_agent, importing TensorFlow quietly first when the save holds a deep agent."""
    if config_is_deep(save):
        quiet_tensorflow()
    return load_agent(save, env=env)


def config_is_deep(save: Path) -> bool:
    tag = read_config(save)["class"]
    return tag not in CLASSES or not is_tabular(CLASSES[tag])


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
    saving.write_json(out / "run.json", run, allow_nan=True)


def check_new_out(out: Path, sweep_job: bool = False) -> None:
    """A new run or sweep needs a new or empty folder, in no folder a live driver holds (but a sweep's own
    job's, in its OUT). A file there is named as one: "not empty" and "--resume" would send the user after
    a folder that is not there."""
    blocking = saving.file_in_the_way(out)
    if blocking == out:
        raise UsageError(f"--out {out} is a file, not a folder: choose a new folder for --out")
    if blocking is not None:
        raise UsageError(f"--out {out} is inside {blocking}, which is a file: choose a new folder for --out")
    folder_lock.refuse_if_held(out)
    if not sweep_job:
        folder_lock.refuse_if_held_above(out)
    check_empty(out)


def check_empty(out: Path) -> None:
    """Nothing in `out` but its lock: checked again once the lock is held, as another driver may have
    written there between the first look and the lock."""
    if out.is_dir() and folder_lock.entries(out):
        if never_saved(out):
            raise UsageError(f"{out} {NEVER_SAVED}")
        ours = any((out / name).is_file() for name in ("run.json", "config.json", "sweep.json"))
        resume = f", or --resume {out}" if ours else ""
        if (out / "run.json").is_file() and not any(saving.has_save_folder(out / n) for n in RESUMABLE):
            best = out / "best"
            resume = f" (it has no model/ or checkpoint/ to resume; its best/ is a save: --evaluate {best})"
        raise UsageError(f"{out} already exists and is not empty: choose a new --out{resume}")


NEVER_SAVED = "holds a run stopped before its first save: nothing to resume; delete it, or choose a new --out"
"""Said both by a new run and by --resume, so neither sends the user to the other."""


RESUMABLE = ("model", "checkpoint")
"""The saves of a run folder that --resume goes on from (best/ is an evaluation's, not the run's end)."""


def never_saved(folder: Path) -> bool:
    """A run folder (run.json) with no save folder yet: a run killed before its first save (a damaged save
    is not this, and loading it names the damaged file)."""
    saves = (folder / name for name in (*RESUMABLE, "best"))
    return (folder / "run.json").is_file() and not any(saving.has_save_folder(save) for save in saves)


# ---- training -----------------------------------------------------------------------------------------


def check_counts(spec: RunSpec) -> None:
    if spec.timesteps is not None:
        positive_count("--timesteps", spec.timesteps)
    positive_count("--eval-episodes", spec.eval_episodes)
    positive_count("--episodes", spec.episodes)


def check_spec(spec: RunSpec) -> None:
    """What `start_run` would refuse, found without training: a sweep checks every grid point so before any
    run starts, so a bad value is one line and exit 2 rather than a failed run per seed."""
    cls = quiet_agent_class(spec.agent)
    check_counts(spec)
    env = make_env(spec.env, spec.env_kwargs)
    env.close()
    cls.check_spaces(env.observation_space, env.action_space)
    entry = preset(spec.agent, spec.env)["hyperparameters"]
    hyperparameters = registry.with_overrides(entry, spec.hyperparameters)
    cfg.make_config(cls.Config, cls.__name__, hyperparameters)


def start_run(
    spec: RunSpec,
    out: str | os.PathLike | None = None,
    *,
    progress: bool = False,
    verbose: bool = True,
    sweep_job: bool = False,
) -> dict[str, Any]:
    """Train a new run into a new run folder; returns the JSON result (see `report`). `sweep_job`: a run of
    the sweep whose driver holds the folder above."""
    cls = quiet_agent_class(spec.agent)
    entry = preset(spec.agent, spec.env)
    check_counts(spec)
    out = Path(out) if out is not None else default_out(spec.env, spec.agent, spec.seed)
    check_new_out(out, sweep_job)
    env = make_env(spec.env, spec.env_kwargs)
    timesteps = spec.timesteps or preset_timesteps(entry, env) or DEFAULT_TIMESTEPS
    hyperparameters = registry.with_overrides(entry["hyperparameters"], spec.hyperparameters)
    learner = cls(env, seed=spec.seed, **hyperparameters)
    every = max(1, timesteps // 10) if spec.eval_every is None else spec.eval_every
    settled = dataclasses.replace(
        spec,
        timesteps=timesteps,
        eval_every=every,
        checkpoint_every=every if spec.checkpoint_every is None else spec.checkpoint_every,
        stop_when_solved=threshold_of(env) is not None
        if spec.stop_when_solved is None
        else spec.stop_when_solved,
    )
    run = {**dataclasses.asdict(settled), "train_seconds": 0.0, "best_mean_return": None, "best_step": None}
    with folder_lock.holding(out):
        check_empty(out)
        return train(learner, out, run, timesteps, progress=progress, verbose=verbose)


def resume_run(
    folder: str | os.PathLike,
    timesteps: int,
    *,
    out: str | os.PathLike | None = None,
    progress: bool = False,
    verbose: bool = True,
    **settings: Any,
) -> dict[str, Any]:
    """Train `timesteps` more steps from the newest save in `folder`, appending to its run folder.

    A bare save starts a new run folder (`out`). `settings` (eval_every, eval_episodes, checkpoint_every,
    stop_when_solved, episodes; None keeps the run's) override the run's.
    """
    positive_count("--timesteps", timesteps)
    folder_lock.refuse_if_held(Path(folder))
    folder_lock.refuse_if_held_above(Path(folder))  # its run folder's driver, or a live sweep's
    if never_saved(Path(folder)):
        raise UsageError(f"{folder} {NEVER_SAVED}")
    home = run_folder_of(saving.resolve_save(folder, quiet=True))  # a damaged save warns once, below
    go_on = dict(timesteps=timesteps, settings=settings, progress=progress, verbose=verbose)
    if home is not None:
        if out is not None and Path(out).resolve() != home.resolve():
            raise UsageError(f"--out cannot move the run in {home}: resume appends to its own run folder")
        with folder_lock.holding(home):
            for name in ("model", "checkpoint", "best"):  # as train() does, but before a damaged one warns
                saving.check_replaceable(home / name)
            save = saving.resolve_save(folder)  # under the lock: the newest save, not one a driver replaced
            check_env_id((run := read_run(save))["env"])  # `module:EnvId` imports it: the save's id is known
            return _go_on(load_save(save), save, home, run, **go_on)
    save = saving.resolve_save(folder)  # a bare save: start a run folder for it
    learner = load_save(save)
    config = read_config(save)
    every = max(1, timesteps // 10)
    spec = RunSpec(agent=agent_name(learner), env=config.get("env_id"), seed=learner.seed)
    spec = dataclasses.replace(spec, env_kwargs=config.get("env_kwargs", {}), eval_every=every)
    spec.checkpoint_every = every
    spec.stop_when_solved = threshold_of(learner.env) is not None
    run = {**dataclasses.asdict(spec), "train_seconds": 0.0, "best_mean_return": None, "best_step": None}
    home = Path(out) if out is not None else default_out(spec.env, spec.agent, spec.seed)
    check_new_out(home)
    with folder_lock.holding(home):
        check_empty(home)
        return _go_on(learner, save, home, run, **go_on)


def _go_on(
    learner: Any, save: Path, home: Path, run: dict[str, Any], *, timesteps: int, settings: dict[str, Any],
    progress: bool, verbose: bool,
) -> dict[str, Any]:  # fmt: skip
    run.update({k: v for k, v in settings.items() if v is not None})
    if verbose:
        print(f"resuming {save} at step {learner.num_timesteps}")
    return train(learner, home, run, timesteps, progress=progress, verbose=verbose)


def train(
    agent: Any, out: Path, run: dict[str, Any], timesteps: int, *, progress: bool, verbose: bool
) -> dict:
    """Learn with evaluations and checkpoints (run.json kept current), then save, evaluate, draw, report."""
    spec = RunSpec.from_json(run)
    check_counts(spec)  # a resume's own --episodes too: before a step, and before run.json keeps it
    eval_env = make_env(spec.env, spec.env_kwargs)
    threshold = threshold_of(eval_env)
    for save in ("model", "checkpoint", "best"):  # refused now, not after the training the save would lose
        saving.check_replaceable(out / save)
    write_run(out, run)  # before any step: a run killed before its first save still says what it was
    checks = Checks(
        eval_env=eval_env,
        eval_every=spec.eval_every or 0,
        eval_episodes=spec.eval_episodes,
        eval_seed=EVAL_SEED,
        checkpoint_every=spec.checkpoint_every or 0,
        stop_at=threshold if spec.stop_when_solved else None,
        confirm_episodes=spec.episodes,  # the final evaluation's episodes: a stop is a solved report
        confirm_seed=FINAL_SEED,
        best_mean_return=run.get("best_mean_return"),
        best_step=run.get("best_step"),
    )
    with Session(
        out, agent, total_timesteps=timesteps, progress=progress, seconds_offset=run["train_seconds"]
    ) as session:

        def keep_run(checkpoint: bool = True) -> None:  # a best alone: the seconds a resume goes on from stay
            run.update(train_seconds=session.seconds if checkpoint else run["train_seconds"])
            run.update(best_mean_return=checks.best_mean_return, best_step=checks.best_step)
            write_run(out, run)

        solved = learn_with_checks(agent, timesteps, session, checks, on_save=keep_run)
        agent.save(out / "model")
        keep_run()
    value = checks.stop_value if solved else None  # what confirmed the stop, on an env with a model
    return finish_run(
        agent, out, run, eval_env, seed=FINAL_SEED, solved=solved, stop_value=value, verbose=verbose
    )


def run_job(spec: dict[str, Any], out: str) -> dict[str, Any]:
    """One run of a sweep, from JSON: what a backend's worker calls."""
    return start_run(RunSpec.from_json(spec), out, progress=False, verbose=False, sweep_job=True)

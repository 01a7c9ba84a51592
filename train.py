"""Train, watch, evaluate and resume an agent from the command line: a thin shell over the `agents` library.

    python train.py                                            # ActorCritic on CartPole-v1 with its preset
    python train.py --agent q-learning --env RobotMaze-v0 --set learning_rate=0.3
    python train.py --evaluate runs/RUN --episodes 10 --render
    python train.py --resume runs/RUN --timesteps 20000

A run folder holds model/ (the final save), checkpoint/ (the latest periodic save), best/ (the best
evaluated save), run.json (this command's settings and progress), metrics.csv, tensorboard/,
learning_curve.png and, for RobotMaze-v0, policy.png. --resume and --evaluate take a run folder (and use
the newer of model/ and checkpoint/ by step count, so a killed run resumes from its last checkpoint) or a
bare save folder.
"""

from __future__ import annotations

import os

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")  # before anything imports TensorFlow

import argparse
import difflib
import json
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import envs  # noqa: F401 - registers RobotMaze-v0
from agents import AGENTS, agent_class, evaluate, load_agent, plots, preset, saving, sweep
from agents import config as cfg
from agents.base import read_config
from agents.monitor import Checks, Monitor, learn_with_checks, quiet_tensorflow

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


# ---- many runs ----------------------------------------------------------------------------------------


def run_sweep(
    agent: str,
    env: str,
    *,
    seeds: list[int],
    grid: list[str],
    backend: str = "local",
    workers: int | None = None,
    ray_address: str | None = None,
    out: str | os.PathLike | None = None,
    sets: list[str] | None = None,
    verbose: bool = True,
    **options: Any,
) -> dict[str, Any]:
    """Every seed (times every grid point) as an ordinary run of its own, then summary.json and a figure.

    Runs go to OUT/seed_<s>/ or OUT/<key>=<value>/seed_<s>/; each is trained exactly as `run_one` with that
    seed would train it. A run that fails is reported with its seed and error; the others finish.
    """
    check_env_id(env)
    points = sweep.parse_grid(grid)
    sets = list(sets or [])
    for point in points:  # refuse a bad grid value now, not in one worker after the others have run
        typed(agent, split_sets([*sets, *(f"{k}={v}" for k, v in point.items())])[0])
    if workers is not None:
        positive_count("--workers", workers)
    out = Path(out) if out is not None else default_out(env, agent, "sweep")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UsageError(f"{out} already exists and is not empty: choose a new --out")
    jobs, runs = [], []
    for point in points:
        home = out / sweep.point_name(point) if point else out
        for seed in seeds:
            extra = [f"{k}={v}" for k, v in point.items()]
            job = dict(agent=agent, env=env, seed=seed, out=str(home / f"seed_{seed}"), sets=[*sets, *extra])
            jobs.append({**job, **options, "progress": False, "verbose": False})
            runs.append({"seed": seed, "point": point})

    def on_done(i: int, result: dict[str, Any]) -> None:
        what = f"seed {runs[i]['seed']}" + (
            f" {sweep.point_name(runs[i]['point'])}" if runs[i]["point"] else ""
        )
        said = f"mean return {result['mean_return']:.2f}" if result["ok"] else f"FAILED: {result['error']}"
        print(f"[{sum(r.get('ok') is not None for r in runs)}/{len(runs)}] {what}: {said}", file=sys.stderr)

    import train as module  # by name: spawned workers and Ray import this file, never unpickle __main__

    def record(i: int, result: dict[str, Any]) -> None:
        runs[i].update(result)
        on_done(i, result)

    out.mkdir(parents=True, exist_ok=True)
    sweep.run_many(module.run_one, jobs, backend, workers, ray_address, on_done=record)
    summary = {**sweep.summarise(runs, points), "out": str(out), "backend": backend}
    summary["failed"] = sum(not r["ok"] for r in runs)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    groups = {
        sweep.point_name(p): [Path(r["out"]) / "metrics.csv" for r in runs if r["ok"] and r["point"] == p]
        for p in points
    }
    plots.sweep_curves(groups, out / "learning_curves.png", title=f"{agent} on {env}, {len(seeds)} seeds")
    if verbose:
        print(sweep.table(summary))
        print(f"summary: {out / 'summary.json'}")
    return summary


# ---- evaluation ---------------------------------------------------------------------------------------


def evaluate_save(
    folder: str | os.PathLike,
    *,
    episodes: int = 20,
    seed: int | None = None,
    env: str | None = None,
    env_kwargs: dict[str, Any] | None = None,
    render: bool = False,
    gif: str | os.PathLike | None = None,
    verbose: bool = True,
) -> dict[str, Any]:
    """Greedy episodes of a save (on its own env, or on `env`): a table of returns; one shown or recorded."""
    positive_count("--episodes", episodes)
    save = find_save(folder)
    config = read_config(save)
    env_id = env or config.get("env_id")
    kwargs = config.get("env_kwargs", {}) if env is None and not env_kwargs else env_kwargs or {}
    if env_id is None:
        raise UsageError(f"the save at {save} names no env: pass --env")
    eval_env = make_env(env_id, kwargs)
    agent = load_save(save, env=eval_env)
    run = {**read_run(save), "agent": name_of(agent), "env": env_id, "seed": agent.seed}
    seed = FINAL_SEED if seed is None else seed
    if render:
        show_episode(agent, env_id, kwargs, seed)
    if gif is not None:
        frames = plots.episode_gif(agent, make_env(env_id, kwargs, render_mode="rgb_array"), gif, seed=seed)
        if verbose:
            print(f"wrote {gif} ({frames} frames)")
    returns = evaluate(agent, eval_env, episodes, seed=seed)
    result = report(agent, run, save, returns, threshold_of(eval_env))
    if verbose:
        print(f"{type(agent).__name__} from {save} ({agent.num_timesteps} steps) on {env_id}")
        print(" episode      return")
        print("\n".join(f"{i:8d} {r:11.2f}" for i, r in enumerate(returns, 1)))
        print(summary_line(result))
    return result


def show_episode(agent: Any, env_id: str, kwargs: dict[str, Any], seed: int) -> None:
    """ANSI frames in the terminal where the env has them, else a window where a display allows."""
    modes = make_env(env_id, kwargs).metadata.get("render_modes", [])
    tty = sys.stdout.isatty()

    def text_frame(frame: str) -> None:
        print(("\x1b[H\x1b[2J" if tty else "") + frame, flush=True)
        time.sleep(0.25 if tty else 0.0)

    if "ansi" in modes:
        env, on_frame = make_env(env_id, kwargs, render_mode="ansi"), text_frame
    elif "human" in modes and (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        env, on_frame = make_env(env_id, kwargs, render_mode="human"), lambda _frame: None
    else:
        raise UsageError(f"cannot show {env_id}: it has no ansi mode and no display is set; try --gif PATH")
    total, length = plots.play(agent, env, seed, on_frame)
    env.close()
    print(f"shown episode: return {total:.2f} in {length} steps")


# ---- the command line ---------------------------------------------------------------------------------


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line and no usage block: the contract's bad-input shape
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    intro, epilog = __doc__.split("\n\n", 1)
    p = Parser(
        prog="train.py",
        description=intro,
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--evaluate", metavar="DIR", help="evaluate the save in DIR (a run folder or a save)")
    mode.add_argument("--resume", metavar="DIR", help="train --timesteps more steps from the save in DIR")
    add = p.add_argument
    add("--agent", help=f"one of {', '.join(AGENTS)} (default actor-critic)")
    add("--env", help="any registered gymnasium id, RobotMaze-v0 included (default CartPole-v1)")
    add("--timesteps", type=int, metavar="N", help="env steps to train (default: the preset's)")
    add("--seed", type=int, help="random seed (default 0)")
    add("--out", metavar="DIR", help="run folder (default runs/<env>__<agent>__<seed>__<time>)")
    add(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a hyperparameter; desc_file=PATH a maze map; env.KEY=VALUE an env argument",
    )
    add("--map", metavar="PATH", help="RobotMaze map file, one row per line (same as --set desc_file=PATH)")
    add("--eval-every", type=int, metavar="N", help="evaluate every N steps (default: budget/10; 0: never)")
    add("--eval-episodes", type=int, metavar="K", help="episodes of each periodic evaluation (default 10)")
    add("--checkpoint-every", type=int, metavar="N", help="checkpoint every N steps (default: --eval-every)")
    add(
        "--stop-when-solved",
        action=argparse.BooleanOptionalAction,
        help="stop at the first evaluation reaching the env's reward threshold (default: on if it has one)",
    )
    add("--episodes", type=int, default=20, metavar="K", help="episodes of the final evaluation (default 20)")
    add("--render", action="store_true", help="with --evaluate: show one episode")
    add("--gif", metavar="PATH", help="with --evaluate: write one episode as an animated GIF")
    add("--seeds", metavar="SEEDS", help="many runs: a range 0-4 or a list 1,3,7 (one run folder each)")
    add(
        "--grid", action="append", default=[], metavar="KEY=V1,V2", help="with --seeds: a hyperparameter grid"
    )
    add("--backend", choices=("local", "ray"), default="local", help="where many runs go (default local)")
    add("--workers", type=int, metavar="N", help="local backend: parallel runs (default: the cores)")
    add("--ray-address", metavar="ADDR", help="ray backend: a cluster's HOST:PORT (default: a local Ray)")
    add("--json", action="store_true", help="print the result as one JSON object, the last line of stdout")
    add("--no-progress", action="store_true", help="no progress bar")
    return p


def dispatch(args: argparse.Namespace) -> dict[str, Any]:
    progress = not args.no_progress and (sys.stderr.isatty() or not args.json)
    verbose = not args.json or sys.stdout.isatty()
    settings = dict(eval_every=args.eval_every, checkpoint_every=args.checkpoint_every)
    for flag, value in settings.items():
        if value is not None and value < 0:
            raise UsageError(f"--{flag.replace('_', '-')} must be >= 0, got {value}")
    sets = [*args.set, *([f"desc_file={args.map}"] if args.map else [])]
    if args.evaluate is not None:
        hyperparameters, env_kwargs = split_sets(sets)
        _refuse({"--timesteps": args.timesteps, "--agent": args.agent}, "does not apply to --evaluate")
        _refuse(
            {f"--set {k}": hyperparameters[k] for k in hyperparameters}, "is a hyperparameter: training only"
        )
        return evaluate_save(
            args.evaluate,
            episodes=args.episodes,
            seed=args.seed,
            env=args.env,
            env_kwargs=env_kwargs,
            render=args.render,
            gif=args.gif,
            verbose=verbose,
        )
    _refuse({"--render": args.render or None, "--gif": args.gif}, "goes only with --evaluate DIR")
    settings.update(stop_when_solved=args.stop_when_solved, eval_episodes=args.eval_episodes)
    if args.resume is not None:
        given = {"--agent": args.agent, "--env": args.env, "--seed": args.seed, "--set": sets or None}
        _refuse(given, "cannot be used with --resume: the save decides it")
        if args.timesteps is None:
            raise UsageError("--resume needs --timesteps N, the number of steps to add")
        return resume(
            args.resume,
            args.timesteps,
            out=args.out,
            episodes=args.episodes,
            progress=progress,
            verbose=verbose,
            **settings,
        )
    agent = args.agent or "actor-critic"
    settings["eval_episodes"] = 10 if args.eval_episodes is None else args.eval_episodes
    if args.seeds is not None or args.grid:
        _refuse({"--seed": args.seed}, "cannot be used with --seeds")
        return run_sweep(
            agent,
            args.env or "CartPole-v1",
            seeds=sweep.parse_seeds(args.seeds if args.seeds is not None else "0"),
            grid=args.grid,
            backend=args.backend,
            workers=args.workers,
            ray_address=args.ray_address,
            out=args.out,
            sets=sets,
            verbose=verbose,
            timesteps=args.timesteps,
            episodes=args.episodes,
            **settings,
        )
    _refuse({"--workers": args.workers, "--ray-address": args.ray_address}, "goes only with --seeds")
    return run_one(
        agent,
        args.env or "CartPole-v1",
        timesteps=args.timesteps,
        seed=args.seed or 0,
        out=args.out,
        sets=sets,
        episodes=args.episodes,
        progress=progress,
        verbose=verbose,
        **settings,
    )


def _refuse(given: dict[str, Any], why: str) -> None:
    """Options that mean nothing in this mode are refused rather than silently ignored."""
    for flag, value in given.items():
        if value is not None:
            raise UsageError(f"{flag} {why}")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        result = dispatch(args)
    except BAD_INPUT as e:
        print(f"train.py: error: {' '.join(str(e).split()) or type(e).__name__}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    if args.json:
        print(json.dumps(result))
    return 1 if result.get("failed") else 0


if __name__ == "__main__":
    sys.exit(main())

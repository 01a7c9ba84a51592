"""Train, watch, evaluate and resume an agent from the command line: train.py's parser and its four modes.

    python train.py                                            # ActorCritic on CartPole-v1 with its preset
    python train.py --agent q-learning --env RobotMaze-v0 --set learning_rate=0.3
    python train.py --evaluate runs/RUN --episodes 10 --render
    python train.py --resume runs/RUN --timesteps 20000
    python train.py --agent q-learning --env RobotMaze-v0 --seeds 0-9 --grid learning_rate=0.1,0.5
    python train.py --resume SWEEP_OUT                         # a sweep folder: keeps finished runs

A run folder holds model/ (the final save), checkpoint/ (the latest periodic save), best/ (the best
evaluated save), run.json (this command's settings and progress), metrics.csv, tensorboard/,
learning_curve.png and, for RobotMaze-v0, policy.png. --resume and --evaluate take a run folder (and use
the newer of model/ and checkpoint/ by step count, so a killed run resumes from its last checkpoint) or a
bare save folder.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shlex
import sys
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym

from agents import saving
from agents.base import read_config
from agents.registry import AGENTS
from experiment import sweep
from experiment.inputs import (
    BAD_INPUT,
    UsageError,
    check_env_id,
    integer,
    parse_seeds,
    refuse,
    refuse_repeated_sets,
    registered_id,
    split_sets,
    typed,
)
from experiment.jobs import is_finished
from experiment.playback import evaluate_save
from experiment.runs import RunSpec, default_out, resume_run, run_folder_of, start_run

ZOO_FLAGS = {
    "--hyperparams": "--set KEY=VALUE",
    "-params": "--set KEY=VALUE",
    "--env-kwargs": "--set env.KEY=VALUE",
    "-f": "--out DIR, the run's own folder",
    "--log-folder": "--out DIR, the run's own folder",
    "-i": "--resume DIR",
    "--trained-agent": "--resume DIR",
    "--tensorboard-log": "no flag, every run writes OUT/tensorboard",
    "-tb": "no flag, every run writes OUT/tensorboard",
}
"""rl-zoo3's train.py flags that have another form here, for the error that meets them."""


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line and no usage block: the contract's bad-input shape
        if message.startswith("unrecognized arguments:"):
            given = {word.split("=")[0] for word in message.split()}  # --hyperparams=... too
            zoo = [f"rl-zoo3's {f} here: {ours}" for f, ours in ZOO_FLAGS.items() if f in given]
            message += f" ({'; '.join(zoo)})" if zoo else ""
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
    mode.add_argument(
        "--resume", metavar="DIR", help="train --timesteps more steps from DIR, or finish a sweep OUT"
    )
    add = p.add_argument
    add("--agent", "--algo", help=f"one of {', '.join(AGENTS)} (default actor-critic)")
    add("--env", help="any registered gymnasium id, RobotMaze-v0 included (default CartPole-v1)")
    add(
        "-n",
        "--timesteps",
        "--n-timesteps",
        type=integer,
        metavar="N",
        help="env steps to train (default: the preset's)",
    )
    add("--seed", type=int, help="random seed (default 0)")
    add("--out", metavar="DIR", help="run folder (default runs/<env>__<agent>__<seed>__<time>)")
    add("--set", action="append", default=[], metavar="KEY=VALUE",
        help="a hyperparameter; desc_file=PATH a maze map; env.KEY=VALUE an env argument")  # fmt: skip
    add("--map", metavar="PATH", help="RobotMaze map file, one row per line (same as --set desc_file=PATH)")
    add(
        "--eval-every",
        "--eval-freq",
        type=integer,
        metavar="N",
        help="evaluate every N steps (default: budget/10; 0: never)",
    )
    add("--eval-episodes", type=int, metavar="K", help="episodes of each periodic evaluation (default 10)")
    add(
        "--checkpoint-every",
        "--save-freq",
        type=integer,
        metavar="N",
        help="checkpoint every N steps (default: --eval-every)",
    )
    add("--stop-when-solved", action=argparse.BooleanOptionalAction,
        help="stop at the first evaluation that reaches the env's reward threshold")  # fmt: skip
    add("--episodes", type=int, metavar="K", help="episodes of the final evaluation (default 20)")
    add("--render", action="store_true", help="with --evaluate: show one episode")
    add("--gif", metavar="PATH", help="with --evaluate: write one episode as an animated GIF")
    add("--stochastic", action="store_true", help="with --evaluate: sample actions (default: greedy)")
    add("--seeds", metavar="SEEDS", help="many runs: a range 0-4 or a list 1,3,7 (one run folder each)")
    add(
        "--grid", action="append", default=[], metavar="KEY=V1,V2", help="with --seeds: a hyperparameter grid"
    )
    add("--backend", choices=("local", "ray"), help="where many runs go (default local)")
    add("--workers", type=int, metavar="N", help="parallel runs, on either backend (default: the cores)")
    add(
        "--retries",
        type=int,
        metavar="N",
        help="many runs: times a run whose worker died is redone (default 2)",
    )
    add("--ray-address", metavar="ADDR",
        help="ray backend: a cluster's HOST:PORT (default: $RAY_ADDRESS, else a new Ray here)")  # fmt: skip
    add("--json", action="store_true", help="print the result as one JSON object, the last line of stdout")
    add("--no-progress", action="store_true", help="no progress bar")
    return p


def _settings(args: argparse.Namespace) -> dict[str, Any]:
    """The evaluation and checkpoint options given on the command line (None: not given)."""
    for flag in ("eval_every", "checkpoint_every"):
        value = getattr(args, flag)
        if value is not None and value < 0:
            raise UsageError(f"--{flag.replace('_', '-')} must be >= 0, got {value}")
    names = ("eval_every", "eval_episodes", "checkpoint_every", "stop_when_solved", "episodes")
    return {name: getattr(args, name) for name in names}


def _backend(args: argparse.Namespace) -> dict[str, Any]:
    if args.retries is not None and args.retries < 0:
        raise UsageError(f"--retries must be >= 0, got {args.retries}")
    if args.ray_address is not None and args.backend != "ray":
        raise UsageError("--ray-address goes only with --backend ray")
    given = {
        "backend": args.backend,
        "workers": args.workers,
        "retries": args.retries,
        "ray_address": args.ray_address,
    }
    return {k: v for k, v in given.items() if v is not None}


def _sweep_flags(args: argparse.Namespace) -> dict[str, Any]:
    """The flags only a sweep reads, as refuse() takes them."""
    return {
        "--backend": args.backend,
        "--workers": args.workers,
        "--retries": args.retries,
        "--ray-address": args.ray_address,
    }


def evaluate_mode(args: argparse.Namespace, sets: list[str], verbose: bool) -> dict[str, Any]:
    hyperparameters, env_kwargs = split_sets(sets)
    refuse({"--timesteps": args.timesteps, "--agent": args.agent}, "does not apply to --evaluate")
    training = {f"--{k.replace('_', '-')}": v for k, v in _settings(args).items() if k != "episodes"}
    planned = {"--seeds": args.seeds, "--grid": args.grid or None, "--out": args.out}
    refuse({**planned, **_sweep_flags(args), **training}, "does not apply to --evaluate")
    refuse({f"--set {k}": v for k, v in hyperparameters.items()}, "is a hyperparameter: training only")
    return evaluate_save(
        args.evaluate,
        episodes=20 if args.episodes is None else args.episodes,
        seed=args.seed,
        env=args.env,
        env_kwargs=env_kwargs,
        render=args.render,
        gif=args.gif,
        deterministic=not args.stochastic,
        verbose=verbose,
    )


def resume_mode(args: argparse.Namespace, sets: list[str], progress: bool, verbose: bool) -> dict[str, Any]:
    given = {"--agent": args.agent, "--env": args.env, "--seed": args.seed, "--set": sets or None}
    refuse(given, "cannot be used with --resume: the save decides it")
    planned = {"--seeds": args.seeds, "--grid": args.grid or None}
    refuse(planned, "cannot be used with --resume: the run's or the sweep's plan decides it")
    if sweep.is_sweep(args.resume):
        refuse({"--out": args.out}, "cannot be used with --resume of a sweep: it resumes in its own folder")
        flags = {"--" + k.replace("_", "-"): v for k, v in _settings(args).items()}  # --eval-every, ...
        flags["--timesteps"] = args.timesteps
        refuse(flags, "cannot be used with --resume of a sweep: its plan decides it")
        return sweep.resume_sweep(args.resume, verbose=verbose, **_backend(args))
    refuse(_sweep_flags(args), "goes only with a sweep")
    run = run_folder_of(Path(args.resume).resolve())
    above = next((folder for folder in run.parents if sweep.is_sweep(folder)), None) if run else None
    if above is not None and is_finished(run):  # its result.json and the sweep's summary would go stale
        raise UsageError(f"{run} is a finished run of the sweep in {above}: copy it out to train it on")
    if args.timesteps is None:
        raise UsageError("--resume needs --timesteps N, the number of steps to add")
    if args.stop_when_solved:
        _refuse_unsolvable(read_config(saving.resolve_save(args.resume, quiet=True)).get("env_id"))
    return resume_run(
        args.resume, args.timesteps, out=args.out, progress=progress, verbose=verbose, **_settings(args)
    )


def _refuse_unsolvable(env: str | None) -> None:
    """--stop-when-solved asked for by name, on an env without a reward threshold, would never stop (a save's
    env of no registered id has none either)."""
    if env is not None:
        check_env_id(env)
    if env is None or gym.spec(registered_id(env)).reward_threshold is None:
        name = env or "the save's env"
        raise UsageError(f"--stop-when-solved needs a reward threshold, and {name} has none")


def train_mode(args: argparse.Namespace, sets: list[str], progress: bool, verbose: bool) -> dict[str, Any]:
    agent, env = args.agent or "actor-critic", args.env or "CartPole-v1"
    settings = {k: v for k, v in _settings(args).items() if v is not None}
    if args.map and registered_id(env) != "RobotMaze-v0":  # another env's desc is no maze map
        raise UsageError(f"--map is a RobotMaze-v0 map file, not an argument of {env}: --set env.KEY=VALUE")
    if args.grid and args.seeds is None:
        raise UsageError("--grid goes only with --seeds (a sweep): --seeds 0 for one seed")
    if args.stop_when_solved:
        _refuse_unsolvable(env)
    if args.seeds is not None:
        refuse({"--seed": args.seed}, "cannot be used with --seeds")
        seeds = parse_seeds(args.seeds)
        args.out = args.out or str(default_out(env, agent, "sweep"))  # named here, so a Ctrl-C can name it
        return sweep.run_sweep(
            agent, env, seeds=seeds, grid=args.grid, out=args.out, sets=sets, verbose=verbose,
            timesteps=args.timesteps, **settings, **_backend(args),
        )  # fmt: skip
    refuse(_sweep_flags(args), "goes only with --seeds")
    hyperparameters, env_kwargs = split_sets(sets)
    spec = RunSpec(
        agent, env, env_kwargs, typed(agent, hyperparameters), seed=args.seed or 0, timesteps=args.timesteps
    )
    spec = dataclasses.replace(spec, **settings)
    return start_run(spec, args.out, progress=progress, verbose=verbose)


def _one_line(message: Warning | str, *_: Any, **__: Any) -> None:
    """A warning as train.py's errors are: one line, not Python's file:line and source line."""
    print(f"train.py: warning: {' '.join(str(message).split())}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    with warnings.catch_warnings():  # restored when main returns (tests call it in-process)
        warnings.showwarning = _one_line
        return _main(argv)


def _main(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    progress = not args.no_progress and (sys.stderr.isatty() or not args.json)
    verbose = not args.json or sys.stdout.isatty()
    sets = [*args.set, *([f"desc_file={args.map}"] if args.map else [])]
    try:
        refuse_repeated_sets(sets)
        if args.eval_every == 0 and args.stop_when_solved:  # a new run's or a resume's
            raise UsageError("--stop-when-solved needs evaluations, and --eval-every 0 makes none")
        if args.evaluate is not None:
            result = evaluate_mode(args, sets, verbose)
        else:
            watching = {"--render": args.render or None, "--gif": args.gif}
            refuse({**watching, "--stochastic": args.stochastic or None}, "goes only with --evaluate DIR")
            mode = resume_mode if args.resume is not None else train_mode
            result = mode(args, sets, progress, verbose)
    except BrokenPipeError:  # stdout's reader left (`| head`): stop quietly, as Unix tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit's flush
        return 141
    except BAD_INPUT as e:
        print(f"train.py: error: {' '.join(str(e).split()) or type(e).__name__}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # a single run has said how to go on (training.py); a sweep says it here
        if args.seeds is not None or (args.resume is not None and sweep.is_sweep(args.resume)):
            where = args.resume or args.out
            flags = {k: v for k, v in _sweep_flags(args).items() if v is not None}  # sweep.json keeps none
            again = "".join(f" {k} {shlex.quote(str(v))}" for k, v in flags.items())  # runs on where it ran
            resume = f"python train.py --resume {shlex.quote(str(where))}{again}"
            said = f"finished runs are kept; go on with: {resume}"
            if where is None or not sweep.is_sweep(where):  # stopped before its plan was written
                said = "the sweep had not begun, so there is nothing to resume"
            print(f"\ninterrupted: {said}", file=sys.stderr)
        return 130
    if args.json:
        print(json.dumps(result))
    return 1 if result.get("failed") else 0

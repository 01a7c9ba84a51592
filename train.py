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
import json
import sys
import time
from typing import Any

from agents import AGENTS, evaluate, plots, sweep
from agents.base import read_config
from agents.runs import (
    BAD_INPUT,
    FINAL_SEED,
    UsageError,
    find_save,
    load_save,
    make_env,
    name_of,
    positive_count,
    read_run,
    report,
    resume,
    run_one,
    split_sets,
    summary_line,
    threshold_of,
)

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
        return sweep.run_sweep(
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

"""Watching a trained agent: one episode (greedy unless asked) frame by frame, in the terminal, a window or a
GIF."""

from __future__ import annotations

import os
import sys
import time
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from agents import env_args, saving
from agents.base import read_config
from agents.evaluation import evaluate, time_limit
from agents.registry import agent_name
from experiment import results, runs
from experiment.inputs import UsageError, make_env, positive_count, registered_id

if TYPE_CHECKING:
    from agents.base import Agent


def play(
    agent: Agent, env: Any, seed: int | None, on_frame: Any, deterministic: bool = True
) -> tuple[float, int]:
    """One episode (greedy unless told), `on_frame(env.render())` after the reset and after every step;
    (return, length). An env with no time limit is cut at PLAY_MAX_STEPS, with a warning: a greedy policy
    that loops would otherwise render (or fill a GIF) forever."""
    cap = None if time_limit(env) is not None else PLAY_MAX_STEPS
    obs, _ = env.reset(seed=seed)
    on_frame(env.render())
    total, length, done = 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(agent.predict(obs, deterministic=deterministic))
        total, length = total + float(reward), length + 1
        on_frame(env.render())
        done = terminated or truncated or length == cap
    if length == cap and not (terminated or truncated):
        warnings.warn(f"the env has no time limit: the episode shown was cut at {cap} steps", stacklevel=2)
    return total, length


PLAY_MAX_STEPS = 1_000
"""Where a watched episode of an env without a time limit is cut (1,000 frames of a GIF fit in memory)."""


def episode_gif(
    agent: Agent, env: Any, out: str | os.PathLike, *, seed: int | None = None, deterministic: bool = True
) -> int:
    """One episode (greedy unless told) as an animated GIF; `env` must render "rgb_array". Returns the frame
    count."""
    from PIL import Image  # pillow comes with matplotlib; imported only for GIFs

    if env.render_mode != "rgb_array":
        raise ValueError(
            f"episode_gif needs an env made with render_mode='rgb_array', not {env.render_mode!r}"
        )
    out = gif_path(out)
    frames: list[Any] = []
    play(agent, env, seed, frames.append, deterministic)
    fps = env.metadata.get("render_fps") or 30
    images = [Image.fromarray(np.asarray(frame, np.uint8)) for frame in frames]
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    images[0].save(
        out, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0
    )
    return len(images)


def gif_path(path: str | os.PathLike) -> Path:
    """Where a GIF goes: a name without a suffix gets ".gif" (as a figure's gets ".png"); another suffix is
    refused, as Pillow picks the format from it (--gif ep.jpg ended in a KeyError, ep in "unknown file
    extension", both after the episode was played)."""
    out = Path(path)
    if not out.suffix:
        return out.with_name(f"{out.name}.gif")
    if out.suffix.lower() != ".gif":
        raise UsageError(f"--gif writes a GIF: {out} should end in .gif")
    return out


def _refuse_sweep_folder(folder: Path) -> None:
    """A sweep's folder holds runs, not a save: say so and name one ("config.json is missing" named none)."""
    if not (folder / "sweep.json").is_file() or (folder / "config.json").is_file():
        return
    runs_in = sorted(p.name for p in folder.iterdir() if (p / "run.json").is_file())
    example = f" (e.g. --evaluate {folder / runs_in[0]})" if runs_in else ""
    raise UsageError(f"{folder} is a sweep's folder, not a save: evaluate one of its runs{example}")


MAP_KEYS = ("desc", "random_map", "map_seed", "n_mines", "n_powers")
"""RobotMaze's arguments that make its map: a user's `desc` or `random_map` replaces a saved map whole."""


def with_saved_env_kwargs(saved: dict[str, Any], given: dict[str, Any]) -> dict[str, Any]:
    """A save's env arguments with the user's laid over them (`--set env.slip=0` keeps the saved map)."""
    if given.keys() & {"desc", "random_map"}:
        saved = {k: v for k, v in saved.items() if k not in MAP_KEYS}
    return {**saved, **given}


def evaluate_save(
    folder: str | os.PathLike,
    *,
    episodes: int = 20,
    seed: int | None = None,
    env: str | None = None,
    env_kwargs: dict[str, Any] | None = None,
    render: bool = False,
    gif: str | os.PathLike | None = None,
    deterministic: bool = True,
    verbose: bool = True,
) -> dict[str, Any]:
    """Episodes of a save (on its own env, or on `env`), greedy unless `deterministic` is False (rl-zoo3's
    --stochastic; the actions sampled from a stream of `seed`): a table of returns; one shown or recorded."""
    positive_count("--episodes", episodes)
    gif = None if gif is None else gif_path(gif)  # refused before the save is loaded and played
    _refuse_sweep_folder(Path(folder))
    save = saving.resolve_save(folder)
    config = read_config(save)
    env_id = env or config.get("env_id")
    kwargs = dict(env_kwargs or {})
    if env_id is None:
        raise UsageError(f"the save at {save} names no env: pass --env")
    if env is None and env_id not in gym.registry:  # a user's own env, registered by a module of theirs
        raise UsageError(f"the save's env {env_id!r} is not registered here: pass --env MODULE:{env_id}")
    if registered_id(env_id) == config.get("env_id"):  # its own (`module:` or not): the saved arguments,
        unsaved = set(config.get("env_kwargs_unsaved") or [])  # a save could not keep them: given now?
        saved = (
            config.get("env_kwargs", {})
            if unsaved <= kwargs.keys()
            else env_args.saved_env_kwargs(save, config)
        )
        kwargs = with_saved_env_kwargs(dict(saved), kwargs)  # then the user's
    eval_env = make_env(env_id, kwargs)
    agent = runs.load_save(save, env=eval_env)
    run = {**runs.read_run(save), "agent": agent_name(agent), "env": env_id, "seed": agent.seed}
    seed = runs.FINAL_SEED if seed is None else seed
    if render:
        show_episode(agent, env_id, kwargs, seed, deterministic)
    if gif is not None:
        gif_env = make_env(env_id, kwargs, render_mode="rgb_array")
        frames = episode_gif(agent, gif_env, gif, seed=seed, deterministic=deterministic)
        if verbose:
            print(f"wrote {gif} ({frames} frames)")
    returns = evaluate(agent, eval_env, episodes, deterministic, seed=seed)
    result = {**results.report(agent, run, save, returns, eval_env), "deterministic": deterministic}
    if verbose:
        actions = "" if deterministic else ", actions sampled"
        print(f"{type(agent).__name__} from {save} ({agent.num_timesteps} steps) on {env_id}{actions}")
        print(" episode      return")
        print("\n".join(f"{i:8d} {r:11.2f}" for i, r in enumerate(returns, 1)))
        print(results.summary_line(result))
    return result


def show_episode(
    agent: Agent, env_id: str, kwargs: dict[str, Any], seed: int, deterministic: bool = True
) -> None:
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
    total, length = play(agent, env, seed, on_frame, deterministic)
    env.close()
    print(f"shown episode: return {total:.2f} in {length} steps")

"""The one small base class every agent shares: construction, the learn loop, predict's shapes, save/load.

An agent is written in three parts, as a DQN agent is: setup (`_setup`, building tables or networks),
training (`_step`: one env step, or one step of every env, and whatever learning it triggers) and
prediction (`predict`). The base owns only what is the same for all of them.
"""

from __future__ import annotations

import inspect
import math
import os
import warnings
from collections.abc import Callable
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from agents import config as cfg
from agents import env_args, env_checks, saving, space_json
from agents.env_checks import check_count
from agents.global_streams import users_global_streams

try:
    __version__ = version("keras-actor-critic")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0"

Callback = Callable[["Agent"], "bool | None"]
"""Called after every finished training episode with the agent; returning False stops `learn`."""


def make_env(env: gym.Env | str, **kwargs: Any) -> gym.Env:
    """An env id becomes `gym.make(id)`; an env is used as it is."""
    if isinstance(env, str):
        import envs  # noqa: F401 - registers RobotMaze-v0

        return gym.make(env, **kwargs)
    if not isinstance(env, gym.Env):
        raise TypeError(f"env must be a gymnasium Env or an env id string, got {type(env).__name__}")
    return env


def env_id(env: gym.Env) -> str | None:
    spec = getattr(env, "spec", None)
    return spec.id if spec is not None else None


def _elapsed(env: gym.Env) -> int | None:
    """Steps since the env's reset by its time limit (None without one): `learn` compares it across calls to
    see if the user moved the env on between them (best effort: a reset and as many steps go unseen)."""
    return env.get_wrapper_attr("_elapsed_steps") if env.has_wrapper_attr("_elapsed_steps") else None


class Agent:
    """Base of every agent: `Agent(env, *, seed=None, **hyperparameters)`.

    Subclasses set `Config` (a dataclass, one docstring per field) and implement `check_spaces`, `_setup`,
    `_step`, `_act` and, for what a save must hold beyond the base's, `_save` / `_read_state` /
    `_set_state`.
    """

    Config: ClassVar[type]
    registry: ClassVar[dict[str, type[Agent]]] = {}
    """Every Agent class by name (a save's tag), so load_agent finds a user's subclass once imported."""
    retired_hyperparameters: ClassVar[dict[str, Any]] = {}  # names dropped, with the value they behaved by
    added_hyperparameters: ClassVar[dict[str, Any]] = {}  # names added since older saves, the same
    max_seed: ClassVar[float] = math.inf  # the deep agents': Keras takes no seed of 2**32 or more

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        Agent.registry[cls.__name__] = cls

    def __new__(cls, *args: Any, **kwargs: Any) -> Agent:
        """Refuse SB3's `DQN("MlpPolicy", env)` by name, not by Python's "takes 2 positional arguments"."""
        env_checks.check_positionals(cls.__name__, args, kwargs)
        return super().__new__(cls)

    def __init__(self, env: gym.Env | str, *, seed: int | None = None, **hyperparameters: Any) -> None:
        self.config = cfg.make_config(self.Config, type(self).__name__, hyperparameters)
        self.env = self._stepped_env = make_env(env)
        self.observation_space = self.env.observation_space
        self.action_space = self.env.action_space
        self.check_spaces(self.observation_space, self.action_space)
        self._check_obs = env_checks.observation_check(self.observation_space)
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
            raise TypeError(f"seed must be an integer or None, got {seed!r}")
        if seed is not None and not 0 <= seed < self.max_seed:  # numpy would not name it
            raise ValueError(f"seed must be an integer in [0, {self.max_seed}) or None, got {seed!r}")
        self.seed = None if seed is None else int(seed)
        self.num_timesteps, self._learn_calls = 0, 0  # learn() calls: made or not to their end
        self.episode_returns: list[float] = []
        self.episode_lengths: list[int] = []
        seeds = np.random.SeedSequence(self.seed).spawn(2)
        self.rng = np.random.default_rng(seeds[0])
        """Every random draw of training (exploration, env reset seeds) comes from here."""
        self.predict_rng = np.random.default_rng(seeds[1])
        """`predict(deterministic=False)` draws from its own stream so evaluating never shifts training."""
        with users_global_streams():
            self._setup()

    __new__.__signature__ = inspect.signature(__init__)  # what help() and inspect show, not (*args, **kwargs)

    @property
    def env(self) -> gym.Env:
        """The env `learn` steps. Assigned an Env or an env id (as the constructor takes), the agent trains on
        in it from a new episode at the next `learn`, which refuses an env of other spaces."""
        return self._env

    @env.setter
    def env(self, env: gym.Env | str) -> None:
        self._env = make_env(env)

    def set_env(self, env: gym.Env | str) -> None:
        """Stable-Baselines3's name for `agent.env = env`."""
        self.env = env

    # ---- what subclasses provide ------------------------------------------------------------------
    @classmethod
    def check_spaces(cls, observation_space: gym.Space, action_space: gym.Space) -> None:
        raise NotImplementedError

    def _setup(self) -> None:
        raise NotImplementedError

    def _step(self) -> list[tuple[float, int]]:
        """Advance training by one env step (of every env); return the episodes that finished."""
        raise NotImplementedError

    def _act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        """Actions for a batch of observations."""
        raise NotImplementedError

    def _take_env(self, env: gym.Env) -> None:
        """Train on in `env` from a new episode; refused unless its spaces are the agent's (as a load's), and
        then `.env` is the env it trained on again."""
        spaces = {"observation_space": self.observation_space, "action_space": self.action_space}
        try:
            space_json.check_env_fits(
                {k: space_json.space_to_json(v) for k, v in spaces.items()}, env, "agent's"
            )
        except ValueError:
            self.env = self._stepped_env
            raise
        self._obs, self._stepped_env = None, env

    def _after_learn(self) -> None:
        """Called when a learn() returns (ActorCritic checks the rows of a rollout not yet full)."""

    def _save(self, folder: Path) -> None:
        """Write what this agent's learning depends on into `folder`."""

    @classmethod
    def _read_state(cls, folder: Path) -> dict[str, Any]:
        """Read and check every file of a save before anything is changed."""
        return {}

    def _set_state(self, state: dict[str, Any]) -> None:
        """Install what `_read_state` returned."""

    # ---- one env stepped by the agent itself (tabular agents, DQN, DDPG, TD3) ------------------------
    def _reset_env(self) -> Any:
        """Start an episode in `self.env`; returns the first observation. Each reset takes a seed from `rng`
        (about 8 us more than an unseeded one on the maze), so that training after a load continues exactly
        as it would have from a save taken between episodes."""
        self._episode_return, self._episode_length = 0.0, 0
        obs, _ = self.env.reset(seed=self._reset_seed())
        self._check_obs(obs, self.num_timesteps)
        return obs

    def _step_env(self, action: Any) -> tuple[Any, float, bool, bool]:
        """One env step, counted; an observation outside the space or a reward that is not a finite number
        is refused before any learning sees it (agents/env_checks.py)."""
        obs, reward, terminated, truncated, _ = self.env.step(action)
        reward = env_checks.reward_number(reward, self.num_timesteps)
        self._check_obs(obs, self.num_timesteps)
        self.num_timesteps += 1
        self._episode_return += reward
        self._episode_length += 1
        return obs, reward, bool(terminated), bool(truncated)

    def _finished_episode(self) -> list[tuple[float, int]]:
        """The (return, length) of the episode that just ended, for `learn` to record."""
        return [(self._episode_return, self._episode_length)]

    def _reset_seed(self) -> int:
        """A seed for an env reset, drawn from the agent's own stream."""
        return int(self.rng.integers(2**31 - 1))

    # ---- the public surface -----------------------------------------------------------------------
    @property
    def hyperparameters(self) -> dict[str, Any]:
        return cfg.to_json(self.config)

    def learn(self, total_timesteps: int, callback: Callback | None = None) -> Agent:
        """Train for `total_timesteps` more env steps, continuing the episode in progress (a vectorised
        agent advances all its envs together, so it may overshoot by up to n_envs - 1)."""
        end = self.num_timesteps + check_count("total_timesteps", total_timesteps)
        self._learn_calls += 1  # a deep agent checks which weights are trainable once a call
        if callback is not None:
            env_checks.check_callback(callback)
        if self.env is not self._stepped_env:  # `agent.env = other` (SB3's set_env) since the last learn()
            self._take_env(self.env)
        if getattr(self, "_obs", None) is not None and _elapsed(self.env) != self._elapsed_at_return:
            self._obs = None  # the user stepped or reset `env` (`evaluate(agent, agent.env)`): a new episode
        try:
            while self.num_timesteps < end:
                stop = False  # each call sees its episode last; a stop still records the step's others
                for episode_return, length in self._step():
                    self.episode_returns.append(float(episode_return))
                    self.episode_lengths.append(int(length))
                    stop = stop or (callback is not None and env_checks.stops(callback(self)))
                if stop:
                    break
            self._after_learn()
            return self
        except BaseException:  # mid-step (the env's error, a refused observation, Ctrl-C): a new episode next
            self._obs = None
            raise
        finally:
            self._elapsed_at_return = _elapsed(self.env)

    def predict(self, obs: Any, deterministic: bool = True) -> Any:
        """One observation gives one action; a batch gives a batch."""
        if not isinstance(deterministic, (bool, np.bool_)):  # SB3's predict(obs, state, ...) passes a state
            raise TypeError(
                f"deterministic must be True or False, got {deterministic!r} (predict takes no state)"
            )
        batch, single = self._as_batch(obs)
        actions = self._act(batch, deterministic)
        return actions[0] if single else actions

    def _as_batch(self, obs: Any) -> tuple[np.ndarray, bool]:
        space = self.observation_space
        arr = np.asarray(obs)
        if isinstance(space, gym.spaces.Discrete):
            if arr.ndim > 1 or not np.issubdtype(arr.dtype, np.integer):
                raise ValueError(f"observation {obs!r} is not an index of {space}")
            if arr.size and (arr.min() < space.start or arr.max() >= space.start + space.n):
                raise ValueError(f"observation {obs!r} is outside {space}")
            return arr.reshape(-1).astype(np.int64), arr.ndim == 0
        shape = space.shape
        if arr.shape == shape:
            return arr[None].astype(space.dtype), True
        if arr.shape[1:] == shape:
            return arr.astype(space.dtype), False
        raise ValueError(f"observation of shape {arr.shape} does not fit {space}")

    def save(self, path: str | os.PathLike) -> None:
        """Write the agent to the folder `path`, replacing any previous save there in one atomic step."""
        config = {
            "class": type(self).__name__,
            "format": saving.SAVE_FORMAT,
            "version": __version__,
            "hyperparameters": self.hyperparameters,
            "seed": self.seed,
            "env_id": env_id(self.env),
            "env_wrappers": [w.name for w in getattr(self.env.spec, "additional_wrappers", ())],
            **env_args.env_kwargs_json(self.env),
            "observation_space": space_json.space_to_json(self.observation_space),
            "action_space": space_json.space_to_json(self.action_space),
            "num_timesteps": self.num_timesteps,
            "rng": saving.rng_state(self.rng),
            "predict_rng": saving.rng_state(self.predict_rng),
        }
        with saving.atomic_directory(path) as tmp:
            np.savez(
                tmp / "episodes.npz",
                returns=np.asarray(self.episode_returns, np.float64),
                lengths=np.asarray(self.episode_lengths, np.int64),
            )
            self._save(tmp)
            saving.write_config(tmp, config)  # written last: a folder with it is complete

    @classmethod
    def load(cls, path: str | os.PathLike, env: gym.Env | str | None = None) -> Agent:
        """Load a save; everything is read and checked before the agent is built."""
        folder = saving.resolve_save(path)
        config = read_config(folder)
        saved = config["class"]
        if cls is Agent:
            raise TypeError(
                "Agent.load: call load_agent(path), or the .load(path) of the saved agent's class"
            )
        if saved != cls.__name__:
            held, wanted = (("an " if name[:1] in "AEIOU" else "a ") + name for name in (saved, cls.__name__))
            raise ValueError(f"the save at {folder} holds {held}, not {wanted}")
        bare = ""
        if env is None:
            if config.get("env_id") is None:
                raise ValueError(f"the save at {folder} names no env id: pass env=")
            env = make_env(config["env_id"], **env_args.saved_env_kwargs(folder, config))
            if config.get("env_wrappers"):  # a user's: their classes and state are not in the save
                bare = f"inside wrappers {config['env_wrappers']}, which a load without env= does not rebuild"
        env = make_env(env)
        try:
            space_json.check_env_fits(config, env)
        except ValueError as error:
            raise ValueError(f"{error} (trained {bare}: pass env=)" if bare else str(error)) from None
        if bare:
            warnings.warn(f"the save at {folder} was trained {bare}: pass env= to use the same", stacklevel=2)
        returns, lengths = saving.load_episodes(folder / "episodes.npz")
        with users_global_streams():  # keras.saving.load_model draws from Python's `random`
            state = cls._read_state(folder)
        hyperparameters = cfg.from_save(
            config["hyperparameters"], cls.retired_hyperparameters, cls.added_hyperparameters, folder
        )
        agent = cls(env, seed=config.get("seed"), **hyperparameters)
        agent.num_timesteps = int(config["num_timesteps"])
        agent.episode_returns, agent.episode_lengths = returns, lengths
        saving.set_rng_state(agent.rng, config["rng"])
        saving.set_rng_state(agent.predict_rng, config["predict_rng"])
        with users_global_streams():
            agent._set_state(state)
        return agent


def read_config(folder: Path) -> dict[str, Any]:
    """config.json of a save, checked for the keys and the format this version reads."""
    config = saving.read_json(folder / "config.json")
    needed = ("class", "format", "hyperparameters", "observation_space", "action_space", "num_timesteps")
    missing = [k for k in needed if k not in config]
    if missing:
        raise ValueError(f"{folder}/config.json lacks {missing[0]!r}")
    if config["format"] not in saving.READABLE_FORMATS:
        raise ValueError(
            f"{folder} was saved in format {config['format']} by keras-actor-critic "
            f"{config.get('version', '?')}; this version ({__version__}) reads format {saving.SAVE_FORMAT}"
        )
    saving.check_config_fields(folder, config)
    return config

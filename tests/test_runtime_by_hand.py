"""Runtime pieces checked by hand: the vector runner's index checks, the numpy acting chain, the running
statistics in both models, the noises and samplers against their formulas, callbacks, the maze figure."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import keras
import numpy as np
import pytest
from matplotlib import rc_context

from agents import DQN, ActorCritic, QLearning
from agents.deep import bounds
from agents.deep.fast_forward import FastForward
from agents.deep.noise import OrnsteinUhlenbeckNoise
from agents.deep.normalization import ReturnNormalizer
from agents.deep.policies import sample_categorical, sample_gaussian
from experiment.figures import sweep_curves
from experiment.logs import COLUMNS
from experiment.maze_figures import _maze_states, state_values
from experiment.sweep import parse_grid, point_folder, resume_sweep, run_sweep

SMALL = {"n_envs": 2, "n_steps": 4, "hidden": [8]}


class Indices(gym.Env):
    """Discrete(3) observations, episodes of 2 steps; `bad_reset` is each copy's second reset's observation,
    `bad_step` its first step's."""

    observation_space = gym.spaces.Discrete(3)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, bad_reset: int | None = None, bad_step: int | None = None) -> None:
        self.bad_reset, self.bad_step, self.resets, self.t = bad_reset, bad_step, 0, 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[int, dict]:
        super().reset(seed=seed)
        self.resets, self.t = self.resets + 1, 0
        return (self.bad_reset if self.resets == 2 and self.bad_reset is not None else 0), {}

    def step(self, action: Any) -> tuple[int, float, bool, bool, dict]:
        self.t += 1
        obs = self.bad_step if self.t == 1 and self.bad_step is not None else self.t
        return obs, 1.0, self.t == 2, False, {}


@pytest.mark.parametrize(("env", "bad"), [(Indices(bad_reset=-1), -1), (Indices(bad_step=3), 3)])
def test_actor_critic_refuses_an_autoreset_or_index_n_outside_a_discrete_space(
    env: gym.Env, bad: int
) -> None:
    """Catches the autoreset's first observation left unchecked (-1 acts as the one-hot of the last row) and
    an off-by-one letting index n through."""
    with pytest.raises(ValueError, match=rf"observation {bad}: not an index of Discrete\(3\)"):
        ActorCritic(env, seed=900, **SMALL).learn(16)


def test_a_table_agent_refuses_index_n_and_a_box_agent_an_observation_of_another_length() -> None:
    """Catches an off-by-one letting index n through, and a shape check that compares only the rank."""
    with pytest.raises(ValueError, match=r"observation 3 at step 0: not an index of Discrete\(3\)"):
        QLearning(Indices(bad_step=3), seed=908).learn(10)

    class Longer(Indices):
        observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

        def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
            return np.zeros(3, np.float32), {}

        def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
            return np.zeros(3, np.float32), 1.0, False, False, {}

    with pytest.raises(ValueError, match=r"observation of shape \(3,\) at step 0, not Box"):
        DQN(Longer(), seed=908, hidden=[8]).learn(10)


def test_a_negative_rescaling_after_tanh_bounds_the_output_by_its_absolute_scale() -> None:
    """Catches an interval read as (scale * -1, scale * 1) unsorted, which calls a wider actor bounded."""
    inputs = keras.Input((3,))
    tanh = keras.layers.Dense(1, activation="tanh")(inputs)
    low, high = np.array([-2.0]), np.array([2.0])
    wide = keras.Model(inputs, keras.layers.Rescaling(-3.0)(tanh))
    assert [float(v) for v in bounds.output_interval(wide)] == [-3.0, 3.0]
    assert not bounds.is_bounded(wide, low, high)
    assert bounds.is_bounded(keras.Model(inputs, keras.layers.Rescaling(-2.0)(tanh)), low, high)


def test_both_models_normalise_with_the_running_mean_and_variance() -> None:
    """Catches statistics written into the actor only, or the mean without the variance."""
    agent = ActorCritic("Pendulum-v1", seed=901, n_envs=2, n_steps=5, hidden=[8], normalize_observations=True)
    agent.learn(20)  # two updates
    moments = agent.obs_moments
    assert moments.count == 20 and np.all(moments.var != 1.0)
    for model in (agent.actor, agent.critic):
        layer = model.get_layer("obs_norm")
        np.testing.assert_allclose(layer.moving_mean.numpy(), moments.mean, rtol=1e-6)
        np.testing.assert_allclose(layer.moving_variance.numpy(), moments.var, rtol=1e-6)


def test_return_normalizer_restart_forgets_the_discounted_return() -> None:
    """Catches restart() keeping the discounted return of episodes a reset or a load abandoned."""
    norm = ReturnNormalizer(2, gamma=0.9)
    for _ in range(3):
        norm(np.array([1.0, 2.0]), np.array([False, False]))
    norm.restart()
    norm(np.array([1.0, 2.0]), np.array([False, False]))
    np.testing.assert_array_equal(norm.returns, [1.0, 2.0])


def test_ornstein_uhlenbeck_steps_follow_the_discretised_process() -> None:
    """Catches a drift of the wrong sign, theta or dt dropped, or sqrt(dt) mistaken for dt."""
    sigma, theta, dt = np.array([0.3, 0.7]), 2.0, 0.1
    noise = OrnsteinUhlenbeckNoise(sigma, theta=theta, dt=dt)
    rng, twin = np.random.default_rng(902), np.random.default_rng(902)
    x = np.zeros(2)
    for _ in range(20):
        x = x + theta * (0.0 - x) * dt + sigma * np.sqrt(dt) * twin.standard_normal(2)
        np.testing.assert_allclose(noise(rng), x, rtol=1e-12)
    saved = noise.state()
    noise(rng)
    noise.set_state(saved)
    np.testing.assert_array_equal(noise.x, x)
    noise.reset()
    np.testing.assert_array_equal(noise.x, [0.0, 0.0])


def test_gaussian_samples_have_the_policys_mean_and_standard_deviation() -> None:
    """Catches a sampler whose spread is not exp(log_std): the log-probabilities are of another policy."""
    mean = np.tile(np.array([[1.0, -2.0]], np.float32), (20_000, 1))
    log_std = np.array([-1.0, 0.5], np.float32)
    draws = sample_gaussian(mean, log_std, np.random.default_rng(903))
    np.testing.assert_allclose(draws.std(axis=0), np.exp(log_std), rtol=0.02)
    np.testing.assert_allclose(draws.mean(axis=0), [1.0, -2.0], atol=0.03)


def test_categorical_samples_follow_the_softmax() -> None:
    """Catches a sampler whose noise is not Gumbel (argmax then follows no softmax)."""
    logits = np.tile(np.array([[0.0, 1.0, 2.0]]), (20_000, 1))
    draws = sample_categorical(logits, np.random.default_rng(904))
    frequencies = np.bincount(draws, minlength=3) / len(draws)
    np.testing.assert_allclose(frequencies, np.exp(logits[0]) / np.exp(logits[0]).sum(), atol=0.01)


def test_every_layer_the_chain_knows_runs_in_numpy_and_a_capped_relu_never_does() -> None:
    """Catches a known layer refused or miscomputed, and a ReLU's max_value ignored where the probe (at most 3
    on an unbounded space) never reaches the cap."""
    keras.utils.set_random_seed(905)
    space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)
    inputs = keras.Input((4,))
    x = keras.layers.Dense(6, activation="tanh")(inputs)
    x = keras.layers.BatchNormalization()(x)
    x = keras.layers.Activation("elu")(x)
    x = keras.layers.Dropout(0.5)(x)
    x = keras.layers.LayerNormalization()(x)
    x = keras.layers.ReLU()(x)
    x = keras.layers.Rescaling([2.0, -1.0, 0.5, 1.0, 3.0, 1.0], offset=0.25)(x)
    x = keras.layers.Dense(3, use_bias=False)(x)
    model = keras.Model(inputs, x)
    bn = model.layers[2]
    bn.moving_mean.assign(np.linspace(-0.3, 0.3, 6).astype(np.float32))
    bn.moving_variance.assign(np.linspace(0.5, 2.0, 6).astype(np.float32))
    fast = FastForward(model, space)
    obs = np.random.default_rng(905).normal(0, 20, (9, 4)).astype(np.float32)
    assert fast.in_numpy
    np.testing.assert_allclose(fast(obs), model(obs, training=False), rtol=1e-5, atol=1e-4)
    capped = keras.Sequential([keras.Input((1,)), keras.layers.Dense(1), keras.layers.ReLU(max_value=5.0)])
    capped.layers[0].set_weights([np.ones((1, 1), np.float32), np.zeros(1, np.float32)])
    fast = FastForward(capped, gym.spaces.Box(-np.inf, np.inf, (1,), np.float32))
    assert not fast.in_numpy
    np.testing.assert_allclose(fast(np.array([[100.0]], np.float32)), [[5.0]])


def test_a_callback_answering_numpys_false_stops_learn() -> None:
    """Catches np.False_ (what `np.mean(returns) > x` gives) not stopping training."""
    agent = QLearning("RobotMaze-v0", seed=906)
    agent.learn(100_000, callback=lambda a: np.asarray(len(a.episode_lengths)) < 2)
    assert len(agent.episode_lengths) == 2


def test_maze_states_off_the_route_show_a_power_cell_just_after_its_own_power() -> None:
    """Catches a power cell off the greedy route shown with its own power still present."""
    env = gym.make("RobotMaze-v0")
    maze = env.unwrapped
    agent = QLearning(env, seed=907)  # an untouched table: greedy action 0 at the start, the route ends there
    _, states = _maze_states(agent, maze)
    masks = {(r, c): m for r, c, m in (maze.decode(int(s)) for s in states)}
    assert maze.powers == [(0, 3), (2, 5), (4, 6)]
    assert masks[0, 3] == 0b110 and masks[2, 5] == 0b101 and masks[4, 6] == 0b011


def test_state_values_of_a_q_network_are_its_greedy_values() -> None:
    """Catches the maze figure colouring a DQN's cells by anything but max_a Q(s, a)."""
    agent = DQN("RobotMaze-v0", seed=909, hidden=[8])
    states = np.arange(12)
    expected = agent.q_network(states, training=False).numpy().max(axis=1)
    np.testing.assert_allclose(state_values(agent, states), expected, rtol=1e-6)


def test_a_user_stepping_agent_env_between_learns_starts_a_new_episode() -> None:
    """Catches learn() going on from its stale observation after the user reset and stepped agent.env."""
    a, b = QLearning("RobotMaze-v0", seed=910).learn(130), QLearning("RobotMaze-v0", seed=910).learn(130)
    for agent in (a, b):
        agent.env.reset(seed=910)
        for action in (1, 1, 2):
            agent.env.step(action)
    b._obs = None  # what learn() must conclude itself
    a.learn(300)
    b.learn(300)
    assert a.episode_lengths == b.episode_lengths and a.episode_returns == b.episode_returns


def test_a_grid_value_listed_twice_and_names_that_escape_alike_are_told_apart() -> None:
    """Catches two grid points sharing one run folder per seed: a repeated value, or '%' left unescaped."""
    for values in ("0.9,0.9", "0.9,0.90", "0.5,0.9,0.9"):
        with pytest.raises(ValueError, match="twice"):
            parse_grid([f"gamma={values}"])
    assert point_folder("desc_file=a/b") != point_folder("desc_file=a%2Fb")


def write_metrics(path: Path, returns: list[float]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, COLUMNS)
        writer.writeheader()
        for i, r in enumerate(returns):
            writer.writerow({"kind": "train", "step": 10 * (i + 1), "episode": i + 1, "return": r})
    return path


def test_sweep_curves_leave_out_a_run_of_one_episode_and_count_the_seeds_drawn(tmp_path: Path) -> None:
    """Catches a one-episode run drawn as a flat curve, or the legend counting runs it did not draw."""
    runs = [write_metrics(tmp_path / f"s{i}" / "metrics.csv", r) for i, r in enumerate([[1, 2], [4, 5], [6]])]
    with rc_context({"svg.fonttype": "none"}):  # the legend's words as text in the file
        out = sweep_curves({"lr=0.1": runs}, tmp_path / "curves.svg")
    assert "lr=0.1 (2 seeds)" in out.read_text()


def test_a_resumed_sweep_keeps_finished_runs_and_redoes_the_rest(tmp_path: Path) -> None:
    """Catches a resume that runs a finished run again (or keeps a partial one)."""
    out = tmp_path / "sweep"
    options = {"timesteps": 200, "eval_every": 0, "episodes": 1, "workers": 1, "verbose": False}
    run_sweep("q-learning", "RobotMaze-v0", seeds=[900, 901], grid=[], out=out, **options)
    kept = out / "seed_900" / "result.json"
    kept.write_text(json.dumps({**json.loads(kept.read_text()), "train_seconds": -1.0}))  # a mark
    (out / "seed_901" / "result.json").unlink()
    rows = resume_sweep(out, workers=1, verbose=False)["seeds"]
    assert [r["seed"] for r in rows] == [900, 901] and all(r["ok"] for r in rows)
    assert rows[0]["train_seconds"] == -1.0 and rows[1]["train_seconds"] >= 0.0
    assert (out / "seed_901" / "result.json").is_file()

"""The experiment harness's arithmetic and bookkeeping, checked by hand where the suite did not pin it down.

Found by mutation testing (session 40: a mutant of each that the suite let through); each test names the bug
it catches. No training beyond a few hundred steps.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401 - registers RobotMaze-v0
from agents import QLearning, evaluate, saving
from experiment.stats import aggregate, bootstrap_ci, iqm
from experiment.sweep_summary import summarise, table
from experiment.training import Checks, Session, learn_with_checks

RIGHT = 1


def test_the_median_of_an_even_count_is_the_mean_of_the_middle_two() -> None:
    """Catches a median that takes the upper (or lower) middle value of an even number of runs."""
    assert aggregate([1.0, 2.0, 3.0, 10.0])["median"] == 2.5
    assert aggregate([4.0, 1.0])["median"] == 2.5


def _run(
    name: str,
    seed: int,
    ok: bool = True,
    optimal: bool | None = None,
    mean: float = 90.0,
    solved: bool | None = None,
) -> dict:
    """One run of a sweep as `_run_planned` hands it to `summarise`."""
    point = {"learning_rate": float(name.partition("=")[2])}
    run: dict[str, Any] = {"seed": seed, "point": point, "name": name, "ok": ok, "out": f"{name}/seed_{seed}"}
    if not ok:
        return {**run, "error": "ValueError: diverged", "attempts": 3}
    exact = None if optimal is None else {"optimal": optimal, "gap": 0.0 if optimal else 1.5}
    return {
        **run, "attempts": 1, "mean_return": mean, "std_return": 0.0, "num_timesteps": 3000,
        "train_seconds": 1.0, "exact": exact, "solved": solved,
    }  # fmt: skip


def test_a_sweeps_solved_count_is_out_of_every_planned_run() -> None:
    """On an env with a reward threshold: the runs that reached it, failed runs in the denominator."""
    runs = [_run("learning_rate=0.1", 900, solved=True), _run("learning_rate=0.1", 901, solved=False)]
    runs.append(_run("learning_rate=0.1", 902, ok=False))
    summary = summarise(runs, [(runs[0]["name"], runs[0]["point"])])
    agg = summary["aggregate"]["learning_rate=0.1"]
    assert (agg["n"], agg["failed"], agg["solved"], "optimal" in agg) == (2, 1, 1, False)
    assert [row.get("solved") for row in summary["seeds"]] == [True, False, None]
    assert table(summary).splitlines()[0].split()[-1] == "solved" and table(summary).split()[-1] == "1/3"


def test_a_sweeps_optimal_count_is_its_own_points_good_runs_that_are_optimal() -> None:
    """Catches counting every checked run as optimal, a failed run as solved, or another point's runs."""
    runs = [
        _run("learning_rate=0.1", 900, optimal=True, mean=93.0),
        _run("learning_rate=0.1", 901, optimal=False, mean=89.0),
        _run("learning_rate=0.1", 902, ok=False),
        _run("learning_rate=0.5", 900, optimal=True),
        _run("learning_rate=0.5", 901, optimal=True),
        _run("learning_rate=0.5", 902, optimal=True),
    ]
    points = [(r["name"], r["point"]) for r in runs[::3]]
    summary = summarise(runs, points)
    low, high = summary["aggregate"]["learning_rate=0.1"], summary["aggregate"]["learning_rate=0.5"]
    assert (low["n"], low["failed"], low["optimal"], low["mean"]) == (2, 1, 1, 91.0)
    assert (high["n"], high["failed"], high["optimal"]) == (3, 0, 3)
    lines = table(summary).splitlines()  # counts out of every planned run: the failed one counts
    assert lines[0].split()[-2:] == ["min-max", "optimal"]
    assert lines[1].split()[1:4] == ["2", "(+1", "failed)"] and lines[1].split()[-4:] == [
        "89.00",
        "to",
        "93.00",
        "1/3",
    ]
    assert lines[2].split()[1] == "3" and lines[2].split()[-1] == "3/3"
    failed = [row for row in summary["seeds"] if not row["ok"]]
    assert [(row["seed"], row["mean_return"], "optimal" in row) for row in failed] == [(902, None, False)]


def _between_episodes(agent: QLearning, episodes: int) -> QLearning:
    """Learn until `episodes` episodes have finished: a save then needs no episode in progress."""
    return agent.learn(10**6, callback=lambda a: len(a.episode_returns) < episodes)


def test_a_loaded_agent_trains_on_exactly_as_the_saved_one_would(tmp_path: Path) -> None:
    """Catches a load (train.py --resume) that does not restore the training stream's random state."""
    maze = gym.make("RobotMaze-v0", slip=0.2)
    agent = _between_episodes(QLearning(maze, seed=950, epsilon_decay_steps=2000), 5)
    agent.save(tmp_path / "save")
    loaded = QLearning.load(tmp_path / "save", env=gym.make("RobotMaze-v0", slip=0.2))
    assert loaded.rng.bit_generator.state == agent.rng.bit_generator.state
    _between_episodes(agent, 15)
    _between_episodes(loaded, 15)
    assert loaded.episode_returns == agent.episode_returns
    np.testing.assert_array_equal(loaded.q_table, agent.q_table)


def test_evaluation_plays_the_greedy_policy_by_default() -> None:
    """Catches `evaluate` playing the epsilon-greedy behaviour instead of the greedy policy.

    On "SG" the greedy action (right) ends each episode at once with +100; epsilon is 1 throughout, so a
    non-greedy evaluation would mostly bump into the walls."""
    env = gym.make("RobotMaze-v0", desc=["SG"], max_episode_steps=20)
    agent = QLearning(env, seed=951, epsilon_start=1.0, epsilon_decay_steps=0)
    agent.q_table[0] = [0.0, 1.0, 0.0, 0.0]
    assert evaluate(agent, env, n_episodes=10, seed=951) == [100.0] * 10
    assert evaluate(agent, env, n_episodes=10, deterministic=False, seed=951) != [100.0] * 10


def test_a_seeded_evaluation_resets_episode_i_with_seed_plus_i() -> None:
    """Catches every episode of a seeded evaluation replaying the one episode of `seed`.

    Slip 0.5 on a corridor: the greedy policy (always right) takes a random number of steps."""
    env = gym.make("RobotMaze-v0", desc=["S...G"], slip=0.5)
    agent = QLearning(env, seed=952)
    agent.q_table[:, 1] = 1.0
    returns = evaluate(agent, env, n_episodes=4, seed=960)
    assert returns == [evaluate(agent, env, n_episodes=1, seed=960 + i)[0] for i in range(4)]
    assert len(set(returns)) > 1


def test_a_seeded_stochastic_evaluation_leaves_the_agents_stream_where_it_was() -> None:
    """Catches `evaluate(seed=...)` leaving its own stream in `predict_rng` (the agent's would be lost)."""
    env = gym.make("RobotMaze-v0", desc=["S..", "...", "..G"], max_episode_steps=10)
    agent = QLearning(env, seed=953, epsilon_start=0.5, epsilon_decay_steps=0)
    state = agent.predict_rng.bit_generator.state
    first = evaluate(agent, env, n_episodes=3, deterministic=False, seed=970)
    assert agent.predict_rng.bit_generator.state == state
    assert evaluate(agent, env, n_episodes=3, deterministic=False, seed=970) == first


@pytest.mark.parametrize("values", [[3.0], [5.0, 1.0, 3.0]])
def test_the_aggregate_of_odd_counts_keeps_the_middle_value(values: list[float]) -> None:
    """Companion of the even case: the median of an odd count is its middle value, unchanged."""
    assert aggregate(values)["median"] == 3.0


def _eval_steps(folder: Path) -> list[int]:
    with (folder / "metrics.csv").open() as f:
        return [int(row["step"]) for row in csv.DictReader(f) if row["kind"] == "eval"]


def test_evaluations_fall_on_multiples_of_eval_every_after_a_resume(tmp_path: Path) -> None:
    """Catches the next evaluation counted from the resumed step (50 + 40 = 90) instead of at 80, so a
    resumed run would be evaluated at other steps than an uninterrupted one; the best save follows."""
    env = gym.make("RobotMaze-v0", desc=["S..", "...", "..G"], max_episode_steps=20)
    agent = QLearning(env, seed=954).learn(50)
    checks = Checks(eval_env=gym.make("RobotMaze-v0", desc=["S..", "...", "..G"]), eval_every=40)
    with Session(tmp_path, agent, tensorboard=False) as session:
        assert learn_with_checks(agent, 70, session, checks) is False
    assert agent.num_timesteps == 120 and _eval_steps(tmp_path) == [80, 120]
    assert checks.best_step in (80, 120) and (tmp_path / "best" / "config.json").is_file()


def test_iqm_drops_a_quarter_of_the_runs_from_each_end() -> None:
    """Catches trimming the wrong fraction: the suite's by-hand cases are symmetric, so 20 % passed too.

    n = 8: int(8 / 4) = 2 dropped each end, the mean of 1, 2, 3, 10 is 4 (one dropped: 6; none: 8.25)."""
    assert iqm([0.0, 0.0, 1.0, 2.0, 3.0, 10.0, 20.0, 30.0]) == 4.0
    assert iqm([0.0] * 3 + [1.0, 2.0, 4.0, 5.0, 6.0, 9.0] + [100.0] * 3) == 4.5  # n = 12: 3 dropped each end


def test_the_bootstrap_interval_is_of_the_statistic_asked_for() -> None:
    """Catches `bootstrap_ci` computing the IQM's interval whatever `statistic` it is given."""
    values = [0.0, 1.0, 2.0, 3.0, 50.0]
    assert bootstrap_ci(values, statistic=lambda s: 42.0) == (42.0, 42.0)
    assert bootstrap_ci([5.0, 5.0, 7.0], statistic=len) == (3.0, 3.0)  # every resample has the runs' count


def test_json_files_are_replaced_whole_not_rewritten_in_place(tmp_path: Path) -> None:
    """Catches `atomic_write` (run.json, result.json, summary.json, config.json) writing into the file itself.

    Written in place, a kill mid-write leaves a torn file; replaced by a rename, a reader that opened the old
    file (here: a hard link to it) still sees the old content whole, and the path the new one."""
    path = tmp_path / "result.json"
    saving.write_json(path, {"mean_return": 1.0})
    os.link(path, tmp_path / "reader.json")
    saving.write_json(path, {"mean_return": 2.0, "returns": list(range(1000))})
    assert json.loads((tmp_path / "reader.json").read_text()) == {"mean_return": 1.0}
    assert json.loads(path.read_text())["mean_return"] == 2.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["reader.json", "result.json"]  # no temp file left


class Unmodelled(gym.Env):
    """The maze of `desc` with its P table out of sight: an env whose model is not known, as CartPole's."""

    def __init__(self, **kwargs: Any) -> None:
        self._maze = gym.make("RobotMaze-v0", **kwargs).unwrapped
        self.observation_space, self.action_space = self._maze.observation_space, self._maze.action_space

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        return self._maze.reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        return self._maze.step(action)


@pytest.mark.parametrize(("confirm_seed", "solved"), [(900, False), (905, True)])
def test_a_stop_when_solved_needs_the_confirmation_episodes_too(
    tmp_path: Path, confirm_seed: int, solved: bool
) -> None:
    """Catches stopping as solved on one lucky evaluation without the confirmation run reaching the threshold.

    Slip 0.5 on "S...G", the policy fixed at "right" (learning rate 1e-12): the episode of reset seed 902
    returns 93, of 900 86 and of 905 94. With stop_at 93, the evaluation (seed 902) reaches it; the
    confirmation of seed 900 does not (train on to the end), of 905 does (stop at the first evaluation)."""
    env = gym.make("RobotMaze-v0", desc=["S...G"], slip=0.5)
    agent = QLearning(env, seed=955, learning_rate=1e-12)
    agent.q_table[:, RIGHT] = 1.0
    assert [evaluate(agent, env, 1, seed=s)[0] for s in (902, 900, 905)] == [93.0, 86.0, 94.0]
    unmodelled = gym.wrappers.TimeLimit(Unmodelled(desc=["S...G"], slip=0.5), 100)
    checks = Checks(
        eval_env=unmodelled, eval_every=20, eval_episodes=1,
        eval_seed=902, stop_at=93.0, confirm_episodes=1, confirm_seed=confirm_seed,
    )  # fmt: skip
    with Session(tmp_path, agent, tensorboard=False) as session:
        assert learn_with_checks(agent, 40, session, checks) is solved
    assert agent.num_timesteps == (20 if solved else 40)


@pytest.mark.parametrize(("stop_at", "seed", "solved"), [(93.0, 900, True), (93.5, 905, False)])
def test_with_a_known_model_the_stop_is_confirmed_exactly(
    tmp_path: Path, stop_at: float, seed: int, solved: bool
) -> None:
    """The same policy on the maze itself: 4 moves that each succeed half the time take 8 steps on average,
    so its expected return is exactly 100 - 7 = 93. At 93 it stops though the sampled confirmation (seed
    900: 86) would not; at 93.5 it trains on though the evaluation and its sample (seed 905: 94) reach it."""
    env = gym.make("RobotMaze-v0", desc=["S...G"], slip=0.5)
    agent = QLearning(env, seed=955, learning_rate=1e-12)
    agent.q_table[:, RIGHT] = 1.0
    checks = Checks(
        eval_env=gym.make("RobotMaze-v0", desc=["S...G"], slip=0.5), eval_every=20, eval_episodes=1,
        eval_seed=seed if seed == 905 else 902, stop_at=stop_at, confirm_episodes=1, confirm_seed=seed,
    )  # fmt: skip
    with Session(tmp_path, agent, tensorboard=False) as session:
        assert learn_with_checks(agent, 40, session, checks) is solved
    assert agent.num_timesteps == (20 if solved else 40)


def test_a_sweeps_table_keeps_its_columns_under_their_headings_for_long_grid_points() -> None:
    """A grid point of two hyperparameters (`hidden=[16,16],action_noise=ornstein-uhlenbeck`) is longer than
    the first column's 32 characters: its numbers were pushed out from under their headings, each line by
    another amount, and so were wide confidence intervals (-1477.72, -1477.72)."""
    long = "hidden=[16,16],action_noise=ornstein-uhlenbeck"
    runs = [
        {**_run("learning_rate=0.1", 900, mean=-1477.72), "name": long},
        _run("learning_rate=0.5", 900, mean=93.0),
    ]
    lines = table(
        summarise(runs, [(long, runs[0]["point"]), (runs[1]["name"], runs[1]["point"])])
    ).splitlines()
    head = lines[0]
    ends = {word: head.index(word) + len(word) for word in ("runs", "mean", "median", "IQM")}
    for line, mean in zip(lines[1:], ("-1477.72", "93.00"), strict=True):
        assert line.index(mean) + len(mean) == ends["mean"], lines
        assert line.index(" 1 ") + 2 == ends["runs"], lines
    starts = [head.index("95% CI"), head.index("min-max")]
    assert [lines[1].index("[-1477.72"), lines[1].index("-1477.72 to")] == starts, lines

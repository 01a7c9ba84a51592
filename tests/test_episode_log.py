"""Several envs can end episodes on the same step: the callback, metrics.csv and TensorBoard must still see
each episode once, in order (train.py's default job is ActorCritic with 4 envs)."""

from __future__ import annotations

import csv

import pytest

from agents import ActorCritic, Agent


def _calls(agent: ActorCritic, steps: int, stop_at: int | None = None) -> list[tuple[int, int, float]]:
    seen: list[tuple[int, int, float]] = []

    def callback(a: Agent) -> bool:
        seen.append((a.num_timesteps, len(a.episode_returns), a.episode_returns[-1]))
        return stop_at is None or len(a.episode_returns) < stop_at

    agent.learn(steps, callback=callback)
    return seen


def test_each_callback_call_sees_its_own_episode_last():
    agent = ActorCritic("CartPole-v1", seed=0, n_envs=4, n_steps=5)
    seen = _calls(agent, 2000)
    steps = [step for step, _, _ in seen]
    assert len(steps) > len(set(steps)), "no step ended two episodes: the test shows nothing"
    assert [(n, r) for _, n, r in seen] == list(enumerate(agent.episode_returns, 1))


def test_a_stop_on_a_step_that_ended_two_episodes_still_records_both():
    first = _calls(ActorCritic("CartPole-v1", seed=0, n_envs=4, n_steps=5), 2000)
    steps = [step for step, _, _ in first]
    shared = next(i for i in range(1, len(steps)) if steps[i] == steps[i - 1])  # the second of a pair
    agent = ActorCritic("CartPole-v1", seed=0, n_envs=4, n_steps=5)
    seen = _calls(agent, 2000, stop_at=shared)  # stop at the first episode of the pair
    assert len(seen) == shared and seen[-1] == first[shared - 1]
    assert len(agent.episode_returns) == shared + 1  # the pair's second episode is recorded too
    assert agent.num_timesteps == first[shared][0]


def test_metrics_csv_has_a_row_per_episode_with_several_envs(tmp_path):
    from experiment.runs import RunSpec, start_run

    spec = RunSpec(
        "actor-critic", "CartPole-v1", hyperparameters={"n_envs": 4}, timesteps=2000, eval_every=0, episodes=1
    )
    start_run(spec, tmp_path / "run", verbose=False)
    rows = [r for r in csv.DictReader((tmp_path / "run" / "metrics.csv").open()) if r["kind"] == "train"]
    saved = ActorCritic.load(tmp_path / "run" / "model")
    assert [int(r["episode"]) for r in rows] == list(range(1, len(saved.episode_returns) + 1))
    assert [float(r["return"]) for r in rows] == saved.episode_returns
    assert [int(r["length"]) for r in rows] == saved.episode_lengths


def test_ctrl_c_between_an_episodes_record_and_its_log_keeps_the_checkpoint_and_the_log_alike(tmp_path):
    """A Ctrl-C that lands in learn() after an episode is recorded, before the session logs it: the checkpoint
    counted an episode metrics.csv never had, and a resume's episode column jumped by two."""
    from agents import QLearning, load_agent
    from experiment.training import Checks, Session, learn_with_checks

    class InterruptedAtThird(Session):  # the interrupt, injected where a real one can land
        def __call__(self, agent):
            if len(agent.episode_returns) == 3:
                raise KeyboardInterrupt
            super().__call__(agent)

    agent = QLearning("FrozenLake-v1", seed=0)
    with pytest.raises(KeyboardInterrupt), InterruptedAtThird(tmp_path, agent) as session:
        learn_with_checks(agent, 5_000, session, Checks())
    rows = [r for r in (tmp_path / "metrics.csv").read_text().splitlines()[1:] if r.startswith("train")]
    saved = load_agent(tmp_path / "checkpoint")
    assert len(rows) == len(saved.episode_returns) == len(saved.episode_lengths) == 2

"""What a Stable-Baselines3 user writes out of habit does what they mean, or is refused before a step.

Found by an SB3 user's audit: a callback returning numpy's False did not stop, an SB3 callback object failed
only after the first episode, predict(obs, state) acted at random, and `agent.env = other` was used by DQN
but silently ignored by ActorCritic (which went on stepping copies of the old env). A second audit: SB3's
policy string gave Python's count of positional arguments, `agent.env = "CartPole-v1"` (an id) failed at the
next learn(), and SB3's `set_env` was missing.
"""

from __future__ import annotations

import inspect
import re

import gymnasium as gym
import numpy as np
import pytest

from agents import DDPG, DQN, TD3, ActorCritic, QLearning, TabularActorCritic, load_agent, make_agent


def test_a_callback_returning_numpys_false_stops_learn() -> None:
    agent = make_agent("q-learning", "FrozenLake-v1", seed=0)
    agent.learn(5_000, callback=lambda a: np.mean(a.episode_returns[-5:]) > 1e9)  # np.False_ each episode
    assert len(agent.episode_returns) == 1
    going = make_agent("q-learning", "FrozenLake-v1", seed=0).learn(2_000, callback=lambda a: None)
    assert going.num_timesteps == 2_000  # None goes on, as the contract says


@pytest.mark.parametrize(
    "callback",
    [
        [lambda a: None],
        lambda locals_, globals_: True,
        3,
    ],  # a list, SB3's old f(locals, globals), no function
)
def test_a_callback_that_is_not_f_of_the_agent_is_refused_before_a_step(callback) -> None:
    agent = QLearning("FrozenLake-v1", seed=0)
    with pytest.raises(TypeError, match=r"callback must be a function f\(agent\)"):
        agent.learn(1_000, callback=callback)
    assert agent.num_timesteps == 0


def test_predict_takes_no_state_in_deterministics_place() -> None:
    agent = QLearning("FrozenLake-v1", seed=0)
    with pytest.raises(
        TypeError, match=r"deterministic must be True or False, got None \(predict takes no state\)"
    ):
        agent.predict(0, None)
    assert agent.predict(0, np.True_) == agent.predict(0)


@pytest.mark.parametrize("cls", [DQN, ActorCritic])
def test_an_env_assigned_to_the_agent_is_the_one_it_trains_on(cls) -> None:
    agent = cls("CartPole-v1", seed=0).learn(300)
    agent.env = gym.make("CartPole-v1", max_episode_steps=5)
    before = len(agent.episode_returns)
    agent.learn(300)
    assert agent.episode_lengths[before:] and max(agent.episode_lengths[before:]) <= 5
    trained_on = agent.env
    agent.env = gym.make("MountainCar-v0")
    with pytest.raises(ValueError, match="the agent's observation space .* does not fit the env's"):
        agent.learn(10)
    assert agent.env is trained_on  # not left on the refused env, which a save would then record


@pytest.mark.parametrize("cls", [DQN, ActorCritic])
def test_an_env_id_assigned_or_set_with_set_env_is_taken_as_the_constructor_takes_it(cls) -> None:
    """`agent.env = "CartPole-v1"` failed at the next learn() ('str' object has no attribute
    'observation_space'); SB3's `set_env` did not exist."""
    agent = cls(gym.make("CartPole-v1", max_episode_steps=5), seed=907).learn(100)
    agent.env = "CartPole-v1"  # its registered limit of 500 steps
    assert isinstance(agent.env, gym.Env) and agent.env.spec.max_episode_steps == 500
    before = len(agent.episode_returns)
    agent.learn(300)
    assert max(agent.episode_lengths[before:]) > 5
    short = gym.make("CartPole-v1", max_episode_steps=5)
    agent.set_env(short)
    assert agent.env is short
    before = len(agent.episode_returns)
    agent.learn(100)
    assert agent.episode_lengths[before:] and max(agent.episode_lengths[before:]) <= 5
    agent.set_env("MountainCar-v0")
    with pytest.raises(ValueError, match="the agent's observation space .* does not fit the env's"):
        agent.learn(10)
    assert agent.env is short


@pytest.mark.parametrize("cls", [DQN, ActorCritic, QLearning])
def test_sb3s_policy_string_is_refused_naming_it(cls) -> None:
    """`DQN("MlpPolicy", "CartPole-v1")` gave "Agent.__init__() takes 2 positional arguments but 3 were
    given"; the signature help() shows is still the contract's."""
    name = cls.__name__
    with pytest.raises(
        TypeError, match=rf"{name}\('MlpPolicy', env\): Stable-Baselines3's policy string has no"
    ):
        cls("MlpPolicy", "CartPole-v1")
    with pytest.raises(TypeError, match=r"policy string has no place here: pass the env alone"):
        cls("CnnPolicy", env="CartPole-v1")
    assert list(inspect.signature(cls).parameters) == ["env", "seed", "hyperparameters"]  # help() shows it


def test_a_subclass_keeps_its_own_positional_parameters_and_a_policy_field(tmp_path) -> None:
    """The policy-string check runs before any __init__: it must leave a subclass's own signature alone,
    and a hyperparameter named `policy` of a subclass's Config (passed back by its load)."""
    import dataclasses

    @dataclasses.dataclass
    class WithPolicy(QLearning.Config):
        policy: str = "greedy"

    class PositionalQ(QLearning):
        Config = WithPolicy

        def __init__(self, env, rate, **kwargs) -> None:  # rate by position, as its author chose
            super().__init__(env, learning_rate=rate, **kwargs)

    class PolicyFieldQ(QLearning):
        Config = WithPolicy

    assert PositionalQ("FrozenLake-v1", 0.25, seed=908).config.learning_rate == 0.25
    PolicyFieldQ("FrozenLake-v1", seed=908, policy="soft").learn(50).save(tmp_path / "p")
    assert PolicyFieldQ.load(tmp_path / "p").config.policy == "soft"


def test_a_load_that_cannot_use_the_bare_env_says_to_pass_the_wrapped_one(tmp_path) -> None:
    wrapped = gym.wrappers.NormalizeObservation(gym.make("CartPole-v1"))  # its bounds are (-inf, inf)
    DQN(wrapped, seed=0, learning_starts=10).learn(20).save(tmp_path / "a")
    with pytest.raises(
        ValueError, match=r"does not fit.*trained inside wrappers \['NormalizeObservation'\].*pass env="
    ):
        load_agent(tmp_path / "a")
    load_agent(tmp_path / "a", env=gym.wrappers.NormalizeObservation(gym.make("CartPole-v1")))


def test_rl_zoo3s_flags_are_train_pys_own(tmp_path, capsys) -> None:
    """rl-zoo3's --algo, --n-timesteps, --eval-freq and --save-freq are --agent, --timesteps, --eval-every and
    --checkpoint-every; its (and SB3's) agent names get the name used here as a hint."""
    import csv
    import json

    from experiment.cli import main

    out = tmp_path / "run"
    zoo = ["--algo", "q-learning", "--env", "RobotMaze-v0", "--n-timesteps", "2000", "--eval-freq", "500"]
    assert main([*zoo, "--save-freq", "1000", "--out", str(out), "--no-progress"]) == 0
    run = json.loads((out / "run.json").read_text())
    assert (run["agent"], run["timesteps"], run["eval_every"], run["checkpoint_every"]) == (
        "q-learning",
        2000,
        500,
        1000,
    )
    with open(out / "metrics.csv") as f:
        evals = [int(row["step"]) for row in csv.DictReader(f) if row["kind"] == "eval"]
    assert evals == [500, 1000, 1500, 2000]
    capsys.readouterr()
    for name, hint in (("a2c", "actor-critic"), ("QLearning", "q-learning"), ("TD3", "td3")):
        assert main(["--algo", name, "--out", str(tmp_path / name)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"unknown agent {name!r} (did you mean {hint!r}?)" in err[0], err


@pytest.mark.parametrize(
    ("cls", "env", "theirs", "ours"),
    [
        (DQN, "CartPole-v1", "exploration_fraction", "epsilon_decay_steps"),
        (DQN, "CartPole-v1", "exploration_final_eps", "epsilon_end"),
        (DDPG, "Pendulum-v1", "noise_type", "action_noise"),
        (TD3, "Pendulum-v1", "policy_kwargs", "hidden"),
        (ActorCritic, "CartPole-v1", "ent_coef", "entropy_coef"),
    ],
)
def test_sb3s_and_rl_zoo3s_hyperparameter_names_get_ours_as_a_hint(cls, env, theirs, ours, tmp_path, capsys):
    """rl-zoo3's noise_type, SB3's exploration_fraction, ...: refused by name, as before, and now with the
    name they have here, in Python and on train.py's command line alike (an agent without it gets none)."""
    from experiment.cli import main

    hint = f"(SB3's and rl-zoo3's {theirs} is {ours} here"
    with pytest.raises(TypeError, match=re.escape(f"unknown hyperparameter {theirs!r} {hint}")):
        cls(env, **{theirs: 1})
    name = {DQN: "dqn", DDPG: "ddpg", TD3: "td3", ActorCritic: "actor-critic"}[cls]
    assert main(["--agent", name, "--env", env, "--set", f"{theirs}=1", "--out", str(tmp_path / "r")]) == 2
    [line] = capsys.readouterr().err.strip().splitlines()
    assert hint in line
    with pytest.raises(TypeError) as refused:
        TabularActorCritic("FrozenLake-v1", **{theirs: 1})
    assert "SB3's" not in str(refused.value)


@pytest.mark.parametrize("cls", [DQN, DDPG])
def test_sb3s_forms_of_train_freq_and_gradient_steps_are_refused_saying_what_they_are_here(cls) -> None:
    """SB3's gradient_steps=-1 and train_freq=(1, "episode") were refused as out of range and not an
    integer: true, but silent on what they mean here. Now each says it (and is still refused, never read)."""
    env = "CartPole-v1" if cls is DQN else "Pendulum-v1"
    with pytest.raises(ValueError, match=r"gradient_steps=-1 is SB3's .*gradient_steps equal to train_freq"):
        cls(env, gradient_steps=-1)
    for form in [(1, "episode"), [4, "step"]]:
        with pytest.raises(TypeError, match=r"train_freq=.* is SB3's \(n, unit\) form: here train_freq is n"):
            cls(env, train_freq=form)
    assert cls(env, train_freq=4, gradient_steps=4).hyperparameters["gradient_steps"] == 4


class _SB3Noise:
    """The attributes SB3 2.x's NormalActionNoise (and, with `_theta`, its OrnsteinUhlenbeckActionNoise)
    keep: SB3 is bench's extra, not the test suite's, so its objects are stood in for by their layout."""

    def __init__(self, sigma: np.ndarray, theta: float | None = None) -> None:
        self._mu, self._sigma = np.zeros_like(sigma), sigma
        if theta is not None:
            self._theta = theta

    def __repr__(self) -> str:
        return f"NormalActionNoise(mu={self._mu}, sigma={self._sigma})"


@pytest.mark.parametrize("cls", [DDPG, TD3])
def test_an_sb3_action_noise_object_is_refused_naming_our_kind_and_noise_std(cls) -> None:
    """SB3's action_noise=NormalActionNoise(mean, sigma) was refused as 'not one of normal,
    ornstein-uhlenbeck', which said nothing of where its sigma goes. Now the refusal gives the two
    settings that mean the same."""
    with pytest.raises(TypeError, match=r"SB3 noise object: .*action_noise='normal', noise_std=0\.2$"):
        cls("Pendulum-v1", action_noise=_SB3Noise(np.array([0.2])))
    with pytest.raises(TypeError, match=r"action_noise='ornstein-uhlenbeck', noise_std \(one sigma"):
        cls("Pendulum-v1", action_noise=_SB3Noise(np.array([0.2, 0.3]), theta=0.15))
    assert cls("Pendulum-v1", action_noise="normal", noise_std=0.2).hyperparameters["noise_std"] == 0.2

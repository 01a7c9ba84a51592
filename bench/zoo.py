"""rl-zoo3's published hyperparameters and scores as data, and SB3 models built from them as rl-zoo3 does.

Source: github.com/DLR-RM/rl-baselines3-zoo at commit 22e3ff2 (2026-04-23): hyperparams/a2c.yml, dqn.yml,
td3.yml, ddpg.yml (the values were last changed in eec15dc), and benchmark.md for the scores. The dicts below
are the yml entries verbatim, with the `policy_kwargs` strings written as the dicts rl-zoo3 `eval`s them to.

How rl-zoo3's ExperimentManager turns an entry into a model, and what `sb3_model` therefore does alike:
- `n_envs` (default 1): `make_vec_env(env_id, n_envs, seed=seed)`, a DummyVecEnv of Monitor-wrapped envs.
- `normalize: true`: `VecNormalize(venv, gamma=<the entry's gamma>)` (observations and rewards, SB3's other
  defaults; rl-zoo3 passes the algorithm's gamma when the entry has one). Its evaluation env normalises
  observations with the training statistics frozen (training=False, norm_reward=False): see `Greedy`.
- `learning_rate: lin_X`: rl-zoo3's SimpleLinearSchedule, progress_remaining * X, from X to 0 over the run.
- `noise_type` / `noise_std`: NormalActionNoise or OrnsteinUhlenbeckActionNoise with mean 0 and sigma
  noise_std in every action dimension.
- No entry used here has `frame_stack`, `env_wrapper` or `vec_env_wrapper`.
rl-zoo3 trains for `n_timesteps` in one learn() call; a schedule (lin_X, DQN's exploration_fraction) is a
fraction of that. When we train for another total (a cap, a smoke test), `sb3_model` rescales it so that it
stays the same step for step.
"""

from __future__ import annotations

import copy
from typing import Any

ZOO_COMMIT = "22e3ff2450fd92033f7f032915e1f64894a09584"

HYPERPARAMS: dict[str, dict[str, dict[str, Any]]] = {
    "a2c": {  # hyperparams/a2c.yml
        "CartPole-v1": dict(n_envs=8, n_timesteps=5e5, policy="MlpPolicy", ent_coef=0.0),
        "Acrobot-v1": dict(normalize=True, n_envs=16, n_timesteps=5e5, policy="MlpPolicy", ent_coef=0.0),
        "LunarLander-v3": dict(
            n_envs=8, n_timesteps=2e5, policy="MlpPolicy", gamma=0.995, n_steps=5,
            learning_rate="lin_0.00083", ent_coef=0.00001,
        ),
        "MountainCar-v0": dict(normalize=True, n_envs=16, n_timesteps=1e6, policy="MlpPolicy", ent_coef=0.0),
        "Pendulum-v1": dict(  # "Tuned"
            normalize=True, n_envs=8, n_timesteps=1e6, policy="MlpPolicy", ent_coef=0.0, max_grad_norm=0.5,
            n_steps=8, gae_lambda=0.9, vf_coef=0.4, gamma=0.9, use_rms_prop=True,
            normalize_advantage=False, learning_rate="lin_7e-4", use_sde=True,
            policy_kwargs=dict(log_std_init=-2, ortho_init=False),
        ),
        "MountainCarContinuous-v0": dict(  # "Tuned"
            normalize=True, n_envs=4, n_steps=100, n_timesteps=1e5, policy="MlpPolicy", ent_coef=0.0,
            use_sde=True, sde_sample_freq=16, policy_kwargs=dict(log_std_init=0.0, ortho_init=False),
        ),
    },
    "dqn": {  # hyperparams/dqn.yml
        "CartPole-v1": dict(  # "Almost Tuned"
            n_timesteps=5e4, policy="MlpPolicy", learning_rate=2.3e-3, batch_size=64, buffer_size=100_000,
            learning_starts=1000, gamma=0.99, target_update_interval=10, train_freq=256, gradient_steps=128,
            exploration_fraction=0.16, exploration_final_eps=0.04, policy_kwargs=dict(net_arch=[256, 256]),
        ),
        "Acrobot-v1": dict(  # "Tuned"
            n_timesteps=1e5, policy="MlpPolicy", learning_rate=6.3e-4, batch_size=128, buffer_size=50_000,
            learning_starts=0, gamma=0.99, target_update_interval=250, train_freq=4, gradient_steps=-1,
            exploration_fraction=0.12, exploration_final_eps=0.1, policy_kwargs=dict(net_arch=[256, 256]),
        ),
        "LunarLander-v3": dict(  # "Tuned"
            n_timesteps=1e5, policy="MlpPolicy", learning_rate=6.3e-4, batch_size=128, buffer_size=50_000,
            learning_starts=0, gamma=0.99, target_update_interval=250, train_freq=4, gradient_steps=-1,
            exploration_fraction=0.12, exploration_final_eps=0.1, policy_kwargs=dict(net_arch=[256, 256]),
        ),
        "MountainCar-v0": dict(  # "Tuned"
            n_timesteps=1.2e5, policy="MlpPolicy", learning_rate=4e-3, batch_size=128, buffer_size=10_000,
            learning_starts=1000, gamma=0.98, target_update_interval=600, train_freq=16, gradient_steps=8,
            exploration_fraction=0.2, exploration_final_eps=0.07, policy_kwargs=dict(net_arch=[256, 256]),
        ),
    },
    "td3": {  # hyperparams/td3.yml (SB3's TD3 defaults otherwise: tau 0.005, batch 256, policy_delay 2, ...)
        "Pendulum-v1": dict(
            n_timesteps=20_000, policy="MlpPolicy", gamma=0.98, buffer_size=200_000, learning_starts=10_000,
            noise_type="normal", noise_std=0.1, gradient_steps=1, train_freq=1, learning_rate=1e-3,
            policy_kwargs=dict(net_arch=[400, 300]),
        ),
        "LunarLanderContinuous-v3": dict(
            n_timesteps=3e5, policy="MlpPolicy", gamma=0.98, buffer_size=200_000, learning_starts=10_000,
            noise_type="normal", noise_std=0.1, gradient_steps=1, train_freq=1, learning_rate=1e-3,
            policy_kwargs=dict(net_arch=[400, 300]),
        ),
        "MountainCarContinuous-v0": dict(
            n_timesteps=300_000, policy="MlpPolicy", noise_type="ornstein-uhlenbeck", noise_std=0.5,
            gradient_steps=1, train_freq=1, learning_rate=1e-3, batch_size=256,
            policy_kwargs=dict(net_arch=[400, 300]),
        ),
    },
    # "ddpg": below, hyperparams/ddpg.yml's entries for these three envs are td3.yml's, key for key
}  # fmt: skip

HYPERPARAMS["ddpg"] = copy.deepcopy(HYPERPARAMS["td3"])  # hyperparams/ddpg.yml (same entries at 22e3ff2)

SCORES: dict[tuple[str, str], float] = {
    # benchmark.md, "mean_reward" of one trained agent with its deterministic policy over ~150k eval steps.
    # rl-zoo3 measured LunarLander(Continuous) on -v2; the yml entries above are its -v3 ones.
    ("a2c", "CartPole-v1"): 500.000,
    ("a2c", "Acrobot-v1"): -83.353,
    ("a2c", "LunarLander-v3"): 155.751,
    ("a2c", "MountainCar-v0"): -111.263,
    ("a2c", "Pendulum-v1"): -162.965,
    ("a2c", "MountainCarContinuous-v0"): 91.166,
    ("dqn", "CartPole-v1"): 500.000,
    ("dqn", "Acrobot-v1"): -76.639,
    ("dqn", "LunarLander-v3"): 154.382,
    ("dqn", "MountainCar-v0"): -100.849,
    ("td3", "Pendulum-v1"): -151.855,
    ("td3", "LunarLanderContinuous-v3"): 207.451,
    ("td3", "MountainCarContinuous-v0"): 93.483,
    ("ddpg", "Pendulum-v1"): -152.099,
    ("ddpg", "LunarLanderContinuous-v3"): 230.217,
    ("ddpg", "MountainCarContinuous-v0"): 93.512,
}


def import_sb3() -> str:
    """Import SB3 and what it imports lazily, so that the training clock never runs over an import.

    torch's optimisers import torch._dynamo on first construction: 1-3 s on this machine, an import like
    TensorFlow's, which the protocol keeps off the clock for both sides (docs/evaluation.md).
    """
    import stable_baselines3
    import torch._dynamo  # noqa: F401

    return stable_baselines3.__version__


class LinearSchedule:
    """rl-zoo3's `lin_X` (SimpleLinearSchedule) measured in env steps of rl-zoo3's n_timesteps, whatever
    the total the model is trained for: X at step 0, 0 at step n_timesteps (and after)."""

    def __init__(self, initial: float, n_timesteps: int, total_timesteps: int) -> None:
        self.initial, self.n_timesteps, self.total = initial, n_timesteps, total_timesteps

    def __call__(self, progress_remaining: float) -> float:
        steps = (1.0 - progress_remaining) * self.total
        return self.initial * max(0.0, 1.0 - steps / self.n_timesteps)


def hyperparameters(algo: str, env_id: str) -> dict[str, Any]:
    """A deep copy of rl-zoo3's entry (SB3 adds to the policy_kwargs it is given); KeyError naming what
    rl-zoo3 has when it has no entry for the pair."""
    if env_id not in HYPERPARAMS.get(algo, {}):
        raise KeyError(f"no rl-zoo3 entry for {algo} on {env_id}; have: {sorted(HYPERPARAMS.get(algo, {}))}")
    return copy.deepcopy(HYPERPARAMS[algo][env_id])


def sb3_model(
    algo: str,
    env_id: str,
    seed: int,
    total_timesteps: int | None = None,
    net_arch: list[int] | None = None,
) -> tuple[Any, Any]:
    """(model, VecNormalize or None): SB3's `algo` with rl-zoo3's hyperparameters, on CPU, to be trained with
    one `model.learn(total_timesteps)` (default: rl-zoo3's n_timesteps); `net_arch` replaces its networks."""
    import numpy as np
    from stable_baselines3 import A2C, DDPG, DQN, TD3
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise
    from stable_baselines3.common.vec_env import VecNormalize

    hp = hyperparameters(algo, env_id)
    if net_arch is not None:
        hp["policy_kwargs"] = {**hp.get("policy_kwargs", {}), "net_arch": list(net_arch)}
    n_timesteps = int(hp.pop("n_timesteps"))
    total = int(total_timesteps or n_timesteps)
    policy, n_envs, normalize = hp.pop("policy"), hp.pop("n_envs", 1), hp.pop("normalize", False)
    venv = make_vec_env(env_id, n_envs=n_envs, seed=seed)
    norm = None
    if normalize:
        kwargs = dict(normalize) if isinstance(normalize, dict) else {}
        if "gamma" in hp:
            kwargs["gamma"] = hp["gamma"]
        venv = norm = VecNormalize(venv, **kwargs)
    if isinstance(hp.get("learning_rate"), str):
        kind, initial = hp["learning_rate"].split("_")
        assert kind == "lin", hp["learning_rate"]
        hp["learning_rate"] = LinearSchedule(float(initial), n_timesteps, total)
    if "exploration_fraction" in hp:  # of the run's total: keep rl-zoo3's decay length in steps
        hp["exploration_fraction"] = hp["exploration_fraction"] * n_timesteps / total
    noise_type, noise_std = hp.pop("noise_type", None), hp.pop("noise_std", None)
    if noise_type is not None:
        n = venv.action_space.shape[0]
        noise_cls = {"normal": NormalActionNoise, "ornstein-uhlenbeck": OrnsteinUhlenbeckActionNoise}[
            noise_type
        ]
        hp["action_noise"] = noise_cls(mean=np.zeros(n), sigma=noise_std * np.ones(n))
    cls = {"a2c": A2C, "dqn": DQN, "td3": TD3, "ddpg": DDPG}[algo]
    return cls(policy, venv, seed=seed, device="cpu", verbose=0, **hp), norm


def sb3_defaults(algo: str, env_id: str, seed: int) -> tuple[Any, None]:
    """SB3's `algo` as a new user makes it: `A2C("MlpPolicy", env)`, every default, one env."""
    from stable_baselines3 import A2C, DQN
    from stable_baselines3.common.env_util import make_vec_env

    cls = {"a2c": A2C, "dqn": DQN}[algo]
    return cls(
        "MlpPolicy", make_vec_env(env_id, n_envs=1, seed=seed), seed=seed, device="cpu", verbose=0
    ), None


class Greedy:
    """An SB3 model behind `agents.evaluate`: predict(obs, deterministic) -> action, one raw observation in.

    With VecNormalize, observations are normalised with the training statistics, frozen while evaluating
    (training=False; normalize_obs never updates them), as rl-zoo3's evaluation env does.
    """

    def __init__(self, model: Any, norm: Any = None) -> None:
        self.model, self.norm = model, norm

    def predict(self, obs: Any, deterministic: bool = True) -> Any:
        if self.norm is not None:
            obs = self.norm.normalize_obs(obs)
        return self.model.predict(obs, deterministic=deterministic)[0]

    def __enter__(self) -> Greedy:
        if self.norm is not None:
            self.norm.training = False
        return self

    def __exit__(self, *exc: object) -> None:
        if self.norm is not None:
            self.norm.training = True

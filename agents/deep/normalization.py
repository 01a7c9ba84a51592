"""Observation normalisation inside the models, so a saved actor or critic maps raw observations itself;
and reward normalisation by the discounted return's running scale (`ReturnNormalizer`, at the bottom).

The model's first layers compute clip((x - mean) / sqrt(var + 1e-8), -10, 10): an inference-only
BatchNormalization without scale or shift (its moving statistics are the agent's running moments) and a
clip made of built-in layers, as Stable-Baselines3's VecNormalize clips at 10. All built-in layers, so the
`.keras` files still load in plain Keras with safe mode on.

When the statistics move: after each update, from the observations of the rollout it learned from. So an
update computes log pi(a|s) with exactly the normalisation the actor acted with during that rollout (the
on-policy gradient stays exact); the next rollout acts with the new statistics. The first rollout is
unnormalised (mean 0, variance 1).
"""

from __future__ import annotations

import keras
import numpy as np

NORM_LAYER = "obs_norm"
CLIP = 10.0


def normalize_observations(x: keras.KerasTensor) -> keras.KerasTensor:
    """Float32 under any global dtype policy: in bfloat16, (x - mean) / std of a mean of 100 and a deviation
    of 0.1 reads 100.05 as 100.0 (a user's mixed_bfloat16 normalised such observations to noise)."""
    f32 = "float32"
    norm = keras.layers.BatchNormalization(
        center=False, scale=False, epsilon=1e-8, name=NORM_LAYER, dtype=f32
    )
    norm.trainable = False  # the agent writes its statistics; Keras never updates them
    x = norm(x)
    x = keras.layers.Rescaling(1.0 / CLIP, name="obs_clip_in", dtype=f32)(x)
    x = keras.layers.Activation("hard_tanh", name="obs_clip", dtype=f32)(x)
    return keras.layers.Rescaling(CLIP, name="obs_clip_out", dtype=f32)(x)


class RunningMoments:
    """Running count, mean and variance of observations (Chan et al.'s parallel merge), in float64.

    `prefix` names the arrays in a save ("obs_mean", ...; "ret_mean", ... for the return's moments)."""

    def __init__(self, dim: int, prefix: str = "obs") -> None:
        self.prefix = prefix
        self.count = 0.0
        self.mean = np.zeros(dim)
        self.var = np.ones(dim)

    def update(self, batch: np.ndarray) -> None:
        batch = batch.reshape(-1, len(self.mean)).astype(np.float64)
        n = len(batch)
        if n == 0:
            return
        batch_mean, batch_var = batch.mean(0), batch.var(0)
        total = self.count + n
        delta = batch_mean - self.mean
        m2 = self.var * self.count + batch_var * n + np.square(delta) * self.count * n / total
        self.mean = self.mean + delta * n / total
        self.var = m2 / total
        self.count = total

    def arrays(self) -> dict[str, np.ndarray]:
        p = self.prefix
        return {f"{p}_count": np.asarray(self.count), f"{p}_mean": self.mean, f"{p}_var": self.var}

    def set_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        count, mean, var = (arrays.get(f"{self.prefix}_{k}") for k in ("count", "mean", "var"))
        if count is None or mean is None or var is None:
            raise ValueError(f"the save lacks the running statistics {self.prefix}_count/mean/var")
        if mean.shape != self.mean.shape or var.shape != self.var.shape:
            shape = self.mean.shape
            raise ValueError(f"saved {self.prefix} statistics have shape {mean.shape}, expected {shape}")
        self.count = float(count)
        self.mean = mean.astype(np.float64)
        self.var = var.astype(np.float64)

    def write_into(self, models: list[keras.Model]) -> None:
        """Copy the statistics into every model's normalisation layer."""
        for model in models:
            for layer in norm_layers(model):
                layer.moving_mean.assign(self.mean.astype(np.float32))
                layer.moving_variance.assign(self.var.astype(np.float32))


def norm_layers(model: keras.Model) -> list[keras.layers.BatchNormalization]:
    """The layers `RunningMoments.write_into` writes the statistics into: the model's own (not a nested
    model's) BatchNormalization named NORM_LAYER, as `normalize_observations` makes it."""
    return [
        x for x in model.layers if isinstance(x, keras.layers.BatchNormalization) and x.name == NORM_LAYER
    ]


def check_normalizes(model: keras.Model, what: str) -> None:
    """Refuse a model without the normalising layer when the option is on: it would act on raw observations
    while the agent's other model (and its `hyperparameters`) normalise them."""
    if not norm_layers(model):
        raise ValueError(
            f"normalize_observations=True, but the {what} has no {NORM_LAYER!r} layer, so it would see raw "
            "observations: build it on self.observation_input(), or pass normalize_observations=False"
        )


class ReturnNormalizer:
    """Stable-Baselines3 VecNormalize's `norm_reward`, for the rewards an update learns from.

    Per env a running discounted return G <- gamma G + r (zeroed when its episode ends); the variance of G
    over every env and step so far is a running estimate, and each reward is divided by its standard
    deviation and clipped to +-10. Rewards on the scale of a unit return let one set of learning rates
    serve envs whose returns are -500 (Acrobot) or -1000 (Pendulum). Episode returns stay raw.
    """

    def __init__(self, n_envs: int, gamma: float, clip: float = CLIP) -> None:
        self.gamma, self.clip = gamma, clip
        self.returns = np.zeros(n_envs)
        self.moments = RunningMoments(1, prefix="ret")

    def restart(self) -> None:
        """New episodes in every env (a reset, a load): no discounted return carried over."""
        self.returns[:] = 0.0

    def __call__(self, rewards: np.ndarray, done: np.ndarray) -> np.ndarray:
        self.returns = self.returns * self.gamma + rewards
        self.moments.update(self.returns[:, None])
        scaled = np.clip(rewards / np.sqrt(self.moments.var[0] + 1e-8), -self.clip, self.clip)
        self.returns[done] = 0.0
        return scaled

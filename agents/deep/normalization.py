"""Observation normalisation inside the models, so a saved actor or critic maps raw observations itself.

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
    norm = keras.layers.BatchNormalization(center=False, scale=False, epsilon=1e-8, name=NORM_LAYER)
    norm.trainable = False  # the agent writes its statistics; Keras never updates them
    x = norm(x)
    x = keras.layers.Rescaling(1.0 / CLIP, name="obs_clip_in")(x)
    x = keras.layers.Activation("hard_tanh", name="obs_clip")(x)
    return keras.layers.Rescaling(CLIP, name="obs_clip_out")(x)


class RunningMoments:
    """Running count, mean and variance of observations (Chan et al.'s parallel merge), in float64."""

    def __init__(self, dim: int) -> None:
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
        return {"obs_count": np.asarray(self.count), "obs_mean": self.mean, "obs_var": self.var}

    def set_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        if arrays["obs_mean"].shape != self.mean.shape or arrays["obs_var"].shape != self.var.shape:
            raise ValueError(f"saved observation statistics have shape {arrays['obs_mean'].shape}")
        self.count = float(arrays["obs_count"])
        self.mean = arrays["obs_mean"].astype(np.float64)
        self.var = arrays["obs_var"].astype(np.float64)

    def write_into(self, models: list[keras.Model]) -> None:
        """Copy the statistics into every model's normalisation layer."""
        for model in models:
            for layer in model.layers:
                if isinstance(layer, keras.layers.BatchNormalization) and layer.name == NORM_LAYER:
                    layer.moving_mean.assign(self.mean.astype(np.float32))
                    layer.moving_variance.assign(self.var.astype(np.float32))

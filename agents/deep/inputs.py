"""A network's first layers: raw observations in, the float features its hidden layers start from.

Every layer here is float32 whatever Keras' global dtype policy (a notebook's
`keras.mixed_precision.set_global_policy("mixed_bfloat16")` for its own models): a Discrete observation's
index is exact in bfloat16 only to 256 (float16: 2048), so a one-hot of a larger state space taken in the
global policy encoded other states than the agent saw (Taxi-v4's 257 as 256); a flattened or rescaled Box
observation or action reaches DDPG's and TD3's float32 first layers unrounded. A mixed layer after them
rounds its own inputs as it computes.
"""

from __future__ import annotations

import gymnasium as gym
import keras
import numpy as np


def observation_input(space: gym.Space, name: str = "obs") -> tuple[keras.KerasTensor, keras.KerasTensor]:
    """The model's input for raw observations and the float features a network starts from.

    A Discrete observation enters as its integer index and is one-hot encoded by a built-in layer, so a
    saved model maps raw observations to outputs with nothing of this project around it.
    """
    if isinstance(space, gym.spaces.Discrete):
        inputs = keras.Input(shape=(), dtype="int64", name=name)
        if space.start == 0:
            shifted = inputs
        else:
            shifted = keras.layers.Rescaling(1.0, offset=-float(space.start), dtype="float32")(inputs)
        one_hot = keras.layers.CategoryEncoding(
            int(space.n), output_mode="one_hot", name="one_hot", dtype="float32"
        )
        features = one_hot(shifted)
        return inputs, features
    if isinstance(space, gym.spaces.Box):
        inputs = keras.Input(shape=space.shape, dtype="float32", name=name)
        features = keras.layers.Flatten(dtype="float32")(inputs) if len(space.shape) > 1 else inputs
        return inputs, features
    raise ValueError(f"unsupported observation space {space}: use Box or Discrete")


def scaled_to_bounds(x: keras.KerasTensor, space: gym.Space, name: str, owner: str) -> keras.KerasTensor:
    """x (flat features of `space`) mapped from the Box's bounds to [-1, 1], feature by feature, by a fixed
    Rescaling: DDPG's and TD3's critics take their actions so, DQN its observations with `scale_observations`.

    Why: inputs of very different ranges start on one scale (MountainCar: position 1.8 wide, velocity 0.14,
    so an unscaled network barely sees the velocity at first), and the saved model still takes raw inputs (a
    built-in layer: it loads in safe mode, and FastForward replays it in numpy). In float32, as DDPG's
    `_half_range` and `_middle`.
    """
    box = isinstance(space, gym.spaces.Box)
    finite = box and np.isfinite(space.low).all() and np.isfinite(space.high).all()
    if not finite or (space.high <= space.low).any():
        raise ValueError(f"{owner} needs a Box with finite bounds, high > low, got {space}")
    low, high = np.asarray(space.low, np.float32).reshape(-1), np.asarray(space.high, np.float32).reshape(-1)
    half_range, middle = (high - low) / 2, (high + low) / 2
    scale, offset = (1.0 / half_range).tolist(), (-middle / half_range).tolist()
    return keras.layers.Rescaling(scale, offset=offset, name=name, dtype="float32")(x)


def observation_dtype(space: gym.Space) -> np.dtype:
    """How the agents hold observations: a Discrete one as its int64 index, a Box one as float32."""
    return np.dtype(np.int64) if isinstance(space, gym.spaces.Discrete) else np.dtype(np.float32)

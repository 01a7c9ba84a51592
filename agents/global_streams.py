"""The user's process-wide random streams, put back as they were around an agent's build and load.

A deep agent seeds its build with `keras.utils.set_random_seed`, which reseeds Python's `random`, numpy's
global stream and TensorFlow's global seed, and drops Keras' global seed generator (the one `keras.random`
draws from without a seed); Keras' model loading draws from `random`. Each of those is the user's: a
notebook seeded once with `keras.utils.set_random_seed(1)` must draw the same numbers after building an
agent (seed=None included, which seeds from fresh entropy) as without.

TensorFlow's eager seed and its op-seed stream have no public getter: they are read from the eager context
(2.22's `_seed` and `_rng`) and left alone where a TensorFlow lacks them. One thing is not put back: a
random op that the user runs again and again with the same explicit op seed restarts its sequence, as
after any `tf.random.set_seed` (TensorFlow keeps that counter in its kernel cache, which seeding clears).
"""

from __future__ import annotations

import random
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

_KERAS_GENERATOR, _KERAS_SEED = "global_seed_generator", "global_random_seed"  # keras.src's state names


@contextmanager
def users_global_streams() -> Iterator[None]:
    """Python's `random`, numpy's global stream, and (once imported) TensorFlow's global seed and Keras'
    global seed generator as they were before the block."""
    outside = random.getstate(), np.random.get_state()
    backend = _backend_state()
    try:
        yield
    finally:
        random.setstate(outside[0])
        np.random.set_state(outside[1])
        if backend is not None:
            _set_backend_state(backend)


def _backend_state() -> dict[str, Any] | None:
    """TensorFlow's eager seed state and Keras' global seed attributes; None before either is imported
    (a tabular agent's process) or where their internals are not 2.22's / 3.x's."""
    if "tensorflow" not in sys.modules or "keras" not in sys.modules:
        return None
    try:
        from keras.src.backend.common import global_state
        from tensorflow.python.eager import context

        ctx = context.context()
        rng = getattr(ctx, "_rng", None)
        return {
            "ctx": ctx,
            "seed": ctx._seed,
            "rng": None if rng is None else rng.getstate(),
            "keras": {k: global_state.get_global_attribute(k) for k in (_KERAS_GENERATOR, _KERAS_SEED)},
        }
    except (ImportError, AttributeError):
        return None


def _set_backend_state(state: dict[str, Any]) -> None:
    from keras.src.backend.common import global_state

    ctx = state["ctx"]
    ctx._seed = state["seed"]
    if state["rng"] is not None:
        ctx._rng = random.Random()
        ctx._rng.setstate(state["rng"])
    for key, value in state["keras"].items():
        global_state.set_global_attribute(key, value)

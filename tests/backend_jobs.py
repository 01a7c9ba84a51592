"""Jobs that misbehave on purpose, for tests/test_backends.py. Spawned workers import this module by name:
they inherit the parent's sys.path, on which pytest puts tests/."""

from __future__ import annotations

import ctypes
import os
import time
from pathlib import Path
from typing import Any

from experiment.jobs import Job, train_job

PARTIAL = "left-by-the-killed-attempt"


def held_train_job(hold: str, **kwargs: Any) -> dict[str, Any]:
    """train_job, except that its first attempt leaves part of its folder, writes its pid to `hold` and
    waits there to be killed (a test SIGKILLs it). The redo finds `hold` and trains."""
    marker = Path(hold)
    if not marker.exists():
        out = Path(kwargs["out"])
        out.mkdir(parents=True, exist_ok=True)
        (out / PARTIAL).write_text("the redo must not see this\n")
        tmp = marker.with_name(marker.name + ".tmp")
        tmp.write_text(str(os.getpid()))
        os.replace(tmp, marker)
        time.sleep(120)
        raise RuntimeError("held_train_job was not killed")
    return train_job(**kwargs)


def segfault(**kwargs: Any) -> dict[str, Any]:
    """A job whose worker crashes every time, as a native bug would crash it."""
    ctypes.string_at(0)
    raise AssertionError("unreachable")


# ---- what the tests compare --------------------------------------------------------------------------------

TRAIN = "experiment.jobs:train_job"
OPTIMUM = 93.0
"""The default maze's optimal return (envs.solve's greedy policy, rolled out): what q-learning must reach."""


QUICK = {"epsilon_decay_steps": 15_000, "epsilon_decay_per_state": 0.0}
"""A decay that ends within a short job: the preset's lasts 58,800 steps on the default maze (150 x 392)."""


def maze_job(seed: int, out: Path, timesteps: int = 20_000, **extra: Any) -> Job:
    hyperparameters = {**QUICK, **extra.pop("hyperparameters", {})}
    kwargs = {"agent": "q-learning", "env": "RobotMaze-v0", "seed": seed, "timesteps": timesteps, **extra}
    kwargs["hyperparameters"] = hyperparameters
    return Job(TRAIN, kwargs, out=str(out))


def comparable(result: dict[str, Any]) -> dict[str, Any]:
    """A result without what may differ between two equal runs: wall time, attempts, where it was written."""
    return {k: v for k, v in result.items() if k not in ("train_seconds", "attempts", "out")}


def tables(folder: str | Path) -> dict[str, Any]:
    import numpy as np

    with np.load(Path(folder) / "model" / "tables.npz", allow_pickle=False) as data:
        return {name: data[name] for name in data.files}


def same_tables(a: str | Path, b: str | Path) -> bool:
    import numpy as np

    ta, tb = tables(a), tables(b)
    return ta.keys() == tb.keys() and all(np.array_equal(ta[k], tb[k]) for k in ta)

"""What a resumed agent logs equals what the uninterrupted one logs, not only what it learns.

TD3's actor updates every `policy_delay`-th critic update; a block with none reports the last actor loss
again, which a save did not hold, so a loaded TD3 logged an actor loss of 0 until its next actor update.
"""

from __future__ import annotations

import numpy as np

from agents import TD3

FAST = {"learning_starts": 50, "batch_size": 16, "hidden": [16, 16], "train_freq": 1, "gradient_steps": 1}


def test_a_loaded_td3_reports_the_last_actor_loss(tmp_path) -> None:
    """Saved at the end of Pendulum's first episode (200 steps), where a resume is exact; one and two steps
    on, one of the two updates is a critic's alone."""
    TD3("Pendulum-v1", seed=3, **FAST).learn(200).save(tmp_path / "half")
    for more in (1, 2):
        whole = TD3("Pendulum-v1", seed=3, **FAST).learn(200 + more)
        resumed = TD3.load(tmp_path / "half").learn(more)
        assert resumed.train_metrics() == whole.train_metrics()
        assert whole.train_metrics()["actor_loss"] != 0.0
    # a save from before holds no actor loss: it loads, and logs 0 as it used to until the next actor update
    state = dict(np.load(tmp_path / "half" / "state.npz"))
    np.savez(tmp_path / "half" / "state.npz", **{k: v for k, v in state.items() if k != "actor_loss"})
    losses = [TD3.load(tmp_path / "half").learn(more).train_metrics()["actor_loss"] for more in (1, 2)]
    assert 0.0 in losses

"""A save whose replay.npz holds NaN or infinities is refused on load, naming the array.

Found by a contract check: a DQN save with a NaN observation in replay.npz loaded without a word, and
learn() later stopped with "non-finite weight_norm at step 312", pointing at training, not at the save.
Training itself never stores such a value: it refuses a non-finite observation or reward from the env.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agents import DQN, load_agent


@pytest.fixture(scope="module")
def save(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("dqn") / "s"
    DQN("CartPole-v1", seed=0, learning_starts=20, buffer_size=500).learn(60).save(folder)
    return folder


@pytest.mark.parametrize(("name", "value"), [("obs", np.nan), ("rewards", np.inf), ("next_obs", -np.inf)])
def test_a_replay_buffer_with_a_non_finite_entry_is_refused_naming_it(
    save: Path, tmp_path: Path, name: str, value: float
) -> None:
    arrays = dict(np.load(save / "replay.npz", allow_pickle=False))
    arrays[name] = arrays[name].copy()
    arrays[name].flat[0] = value
    damaged = tmp_path / "s"
    damaged.mkdir()
    for f in save.iterdir():
        (damaged / f.name).write_bytes(f.read_bytes())
    np.savez(damaged / "replay.npz", **arrays)
    with pytest.raises(ValueError, match=rf"replay buffer {name} holds NaN or infinite values"):
        load_agent(damaged)


def test_an_undamaged_replay_buffer_loads_whole(save: Path) -> None:
    agent = load_agent(save)
    saved = np.load(save / "replay.npz", allow_pickle=False)
    assert len(agent.replay_buffer) == 60
    assert np.array_equal(agent.replay_buffer.obs[:60], saved["obs"])

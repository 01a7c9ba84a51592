"""DDPG's and TD3's `dtype_policy="auto"`: bfloat16 products only where the CPU has bfloat16 instructions."""

from __future__ import annotations

import pytest

from agents import make_agent
from agents.deep import networks


@pytest.mark.parametrize(
    "flags, expected",
    [
        ("fpu sse2 avx2 fma avx512f avx512_bf16", "mixed_bfloat16"),  # AVX-512 BF16 (Zen 4, Cooper Lake)
        ("fpu avx2 amx_bf16 amx_tile", "mixed_bfloat16"),  # AMX (Sapphire Rapids)
        ("fpu sse2 avx2 fma avx512f avx512bw", "float32"),  # AVX-512 without bfloat16 products
        ("fpu sse2 avx2 fma", "float32"),
    ],
)
def test_auto_dtype_policy_takes_bfloat16_only_where_the_cpu_multiplies_it(tmp_path, flags, expected):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text(
        f"processor\t: 0\nmodel name\t: x\nflags\t\t: {flags}\n\nprocessor\t: 1\nflags\t\t: {flags}\n"
    )
    assert networks.resolve_dtype_policy("auto", cpuinfo) == expected
    assert networks.resolve_dtype_policy("auto", tmp_path / "missing") == "float32"
    for explicit in ("float32", "mixed_bfloat16"):
        assert networks.resolve_dtype_policy(explicit, cpuinfo) == explicit


def test_the_presets_auto_dtype_policy_builds_this_machines_choice():
    agent = make_agent("td3", "Pendulum-v1", seed=3, learning_starts=10)
    assert agent.hyperparameters["dtype_policy"] == "auto"
    chosen = networks.resolve_dtype_policy("auto")
    for model in (agent.actor, *agent.critics):
        assert {layer.name: layer.dtype_policy.name for layer in model.layers}["hidden_1"] == chosen
    assert agent._acting.in_numpy == (chosen == "float32")  # float32 acts in numpy, bfloat16 in Keras


def test_a_bfloat16_actor_acts_exactly_as_keras_predict_of_its_saved_file(tmp_path):
    """In bfloat16 a traced call (ours, and Keras's own `predict`) fuses ops an eager `model(x)` rounds
    between, so the file's `predict` is the exact reference and an eager call agrees to bfloat16 rounding."""
    import keras
    import numpy as np

    agent = make_agent("td3", "Pendulum-v1", seed=3, learning_starts=50, dtype_policy="mixed_bfloat16")
    agent.learn(120)
    agent.save(tmp_path / "td3")
    model = keras.saving.load_model(tmp_path / "td3" / "actor.keras", safe_mode=True)
    obs = np.random.default_rng(0).uniform(-1, 1, (64, 3)).astype(np.float32)
    actions = agent.predict(obs)
    np.testing.assert_array_equal(actions, model.predict(obs, verbose=0))
    np.testing.assert_allclose(actions, np.asarray(model(obs)), atol=0.02 * 4.0)  # 2% of the action range
    assert np.all(np.abs(actions) <= 2.0)

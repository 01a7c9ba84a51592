"""ActorCritic's update runs without Grappler, and only its own call does; the deep agents' traced functions
are called as concrete ones, so a loop over seeds logs no retracing warning (agents/deep/graph_calls.py)."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import tensorflow as tf
from tensorflow.core.protobuf import config_pb2
from tensorflow.python.eager import context

from agents import DDPG, DQN, ActorCritic
from agents.deep.graph_calls import without_grappler


def _grappler_off() -> bool:
    """Whether a function called now, on this thread, runs with Grappler's meta optimizer disabled."""
    serialized = context.context().function_call_options.config_proto_serialized
    return config_pb2.ConfigProto.FromString(serialized).graph_options.rewrite_options.disable_meta_optimizer


def test_grappler_is_off_for_the_call_only_and_back_on_after_an_error() -> None:
    seen = []

    def probe(x: int) -> int:
        seen.append(_grappler_off())
        if x < 0:
            raise RuntimeError("the call failed")
        return 2 * x

    call = without_grappler(probe)
    before = context.context().function_call_options
    assert not _grappler_off()
    assert call(3) == 6
    with pytest.raises(RuntimeError, match="the call failed"):
        call(-1)
    assert seen == [True, True]
    assert context.context().function_call_options is before and not _grappler_off()


def _trained_weights(seed: int) -> list[np.ndarray]:
    agent = ActorCritic("CartPole-v1", seed=seed, n_envs=2, n_steps=5, hidden=(16,))
    agent.learn(200)
    return [w.numpy() for w in agent.actor.weights + agent.critic.weights]


def test_the_actor_critic_update_is_the_unrewritten_graph_bit_for_bit() -> None:
    """Twenty updates give exactly the weights of a process with Grappler off everywhere (the rewritten
    graph fuses each Dense layer's ops, so its last bits differ: this fails if the update keeps Grappler)."""
    ours = _trained_weights(3)
    tf.config.optimizer.set_experimental_options({"disable_meta_optimizer": True})
    try:
        reference = _trained_weights(3)
    finally:
        tf.config.optimizer.set_experimental_options({"disable_meta_optimizer": False})
    assert not _grappler_off()
    assert all(np.array_equal(a, b) for a, b in zip(ours, reference, strict=True))


class _Records(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


def test_a_loop_over_seeds_logs_no_retracing_warning() -> None:
    """Each agent traces its own tf.function of one lambda; tf.function's detector counted those first traces
    together, and from the fifth DQN on (its target sync is called once in many steps) logged "5 out of the
    last 5 calls to <function DQN._compile.<locals>.<lambda>> triggered tf.function retracing"."""
    records = _Records()
    tf.get_logger().addHandler(records)
    try:
        for seed in range(910, 917):
            DQN("CartPole-v1", seed=seed, learning_starts=20, target_update_interval=50, hidden=[8]).learn(60)
            DDPG("Pendulum-v1", seed=seed, learning_starts=20, batch_size=8, hidden=[8]).learn(25)
    finally:
        tf.get_logger().removeHandler(records)
    assert not [m for m in records.messages if "retracing" in m], records.messages

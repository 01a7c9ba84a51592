"""Calling a traced function without Grappler, TensorFlow's graph rewriter, where it costs more than it saves.

Grappler rewrites a function's graph the first time it is called (fusing ops, folding constants, pruning).
For ActorCritic's update, about 340 ops on batches of 40 to 80 rows, that rewrite is a fixed cost of about
0.05 s of CPU in every process, and the rewritten graph is not faster to run. Measured on a 2-core AMD EPYC
with AVX-512, 2026-12-24, TensorFlow 2.22, the CartPole-v1 preset (three processes each): the first call
took 0.064-0.107 s with Grappler and 0.016-0.045 s without; over 3,000 alternating calls in one process a
call took 0.501 ms with it and 0.472 ms without (medians). The start-up figures `python bench/vs_sb3.py
--only startup --baseline TREE` prints are in bench/results.md.

Without the rewrite a Dense layer's matmul, bias and activation run as three ops instead of one fused op, so
the arithmetic differs in the last bits from the rewritten graph's (the same seed still gives the same
results on the same machine). TensorFlow has no public per-function switch for this: the options a call
runs with are the eager context's per-thread `function_call_options`, so they are swapped around our call
only and restored after it; the rest of the process keeps Grappler.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from tensorflow.core.protobuf import config_pb2


def without_grappler(fn: Callable[..., Any]) -> Callable[..., Any]:
    """`fn` (a traced function or its concrete function), called with Grappler off for this thread's call.

    With a TensorFlow whose internals differ from 2.22's, `fn` itself is returned: the plain call is correct,
    only slower to start.
    """
    try:
        from tensorflow.python.eager import context  # private: FunctionCallOptions has no public API

        ctx = context.context()
        current = ctx.function_call_options
        config = config_pb2.ConfigProto.FromString(current.config_proto_serialized)
        config.graph_options.rewrite_options.disable_meta_optimizer = True
        options = context.FunctionCallOptions(executor_type=current.executor_type, config_proto=config)
    except (ImportError, AttributeError, TypeError, ValueError):
        return fn

    def call(*args: Any) -> Any:
        saved = ctx.function_call_options
        ctx.function_call_options = options
        try:
            return fn(*args)
        finally:
            ctx.function_call_options = saved

    return call


def concrete(fn: Any) -> Callable[..., Any]:
    """A tf.function of fixed signature (or of no arguments), called as its concrete function, traced at the
    first call: the same graph, past tf.function's argument matching and its retracing detector.

    Why: the argument matching costs about 1 ms a call on a loaded machine (TD3 on Pendulum with (64, 64)
    networks took 197 against 162 env steps/s), and the detector counts traces by the Python function
    traced: every agent traces its own tf.function of one function, so in a loop over seeds a function
    called rarely (DQN's target sync) logged "5 out of the last 5 calls ... triggered tf.function retracing"
    from the fifth agent on. The off-policy agents call their update so (`_run_update`, made in `_compile`).
    """
    traced = None

    def call(*args: Any) -> Any:
        nonlocal traced
        if traced is None:
            traced = fn.get_concrete_function()
        return traced(*args)

    return call

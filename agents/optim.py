"""The actor's and critic's optimisers, and their step as one fused TensorFlow kernel per variable.

The optimisers are Keras' own (their state saves and restores through `keras_utils.optimizer_arrays`);
only the arithmetic of a step is handed to TensorFlow's fused kernels, which compute exactly what Keras'
RMSprop (momentum 0, not centred) and Adam compute, in a tenth of the graph ops. For networks this small
those ops, not the maths, are the cost of an update. A test checks both against `apply_gradients`.
"""

from __future__ import annotations

from typing import Any

import keras
import tensorflow as tf


def make_optimizer(name: str, learning_rate: float) -> keras.optimizers.Optimizer:
    """RMSprop as in A2C's paper and Stable-Baselines3 (rho 0.99, eps 1e-5), or Adam (eps 1e-5).

    No `global_clipnorm`: the update clips with `tf.clip_by_global_norm`, a few ops instead of Keras' many.
    """
    if name == "adam":
        return keras.optimizers.Adam(learning_rate, epsilon=1e-5)
    return keras.optimizers.RMSprop(learning_rate, rho=0.99, epsilon=1e-5)


def momentum_slots(variables: list[Any]) -> dict[int, tf.Variable]:
    """RMSprop's fused kernel wants a momentum slot; with momentum 0 it is overwritten every step."""
    return {id(v): tf.Variable(tf.zeros(v.shape)) for v in variables}


def apply_fused(
    optimizer: keras.optimizers.Optimizer,
    grads: list[tf.Tensor],
    variables: list[Any],
    scratch: dict[int, Any],
) -> None:
    """One optimiser step on the optimiser's own slot variables (inside a traced update)."""
    lr = tf.cast(optimizer.learning_rate, tf.float32)
    for grad, var in zip(grads, variables, strict=True):
        i = optimizer._get_variable_index(var)
        if isinstance(optimizer, keras.optimizers.Adam):
            t = tf.cast(optimizer.iterations + 1, tf.float32)
            tf.raw_ops.ResourceApplyAdam(
                var=var.value.handle,
                m=optimizer._momentums[i].value.handle,
                v=optimizer._velocities[i].value.handle,
                beta1_power=optimizer.beta_1**t,
                beta2_power=optimizer.beta_2**t,
                lr=lr,
                beta1=optimizer.beta_1,
                beta2=optimizer.beta_2,
                epsilon=optimizer.epsilon,
                grad=grad,
            )
        else:
            tf.raw_ops.ResourceApplyRMSProp(
                var=var.value.handle,
                ms=optimizer._velocities[i].value.handle,
                mom=scratch[id(var)].handle,
                lr=lr,
                rho=optimizer.rho,
                momentum=0.0,
                epsilon=optimizer.epsilon,
                grad=grad,
            )
    optimizer.iterations.assign_add(1)

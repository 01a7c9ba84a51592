"""What the deep agents' networks share: observation inputs, one MLP builder, optimiser steps.

Every model here is made of built-in Keras layers only, so a saved `.keras` file loads with
`keras.saving.load_model(file)` (safe mode on) without this project.
"""

from __future__ import annotations

import math
import os

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")  # before TensorFlow loads: silence its start-up chatter

from pathlib import Path
from typing import Any

import gymnasium as gym
import keras
import numpy as np
import tensorflow as tf

from agents import env_checks
from agents.config import MAX_SEED as MAX_SEED  # seed_everything's limit
from agents.deep import model_files
from agents.deep.inputs import observation_dtype, observation_input, scaled_to_bounds  # noqa: F401 (their home)


def seed_everything(seed: int | None) -> None:
    """Seed Keras' initialisers and TensorFlow's generators (Python's and numpy's, reset too, come back)."""
    # None: fresh entropy (Keras would draw from Python's `random`, put back after each build: same weights)
    keras.utils.set_random_seed(int(np.random.SeedSequence().generate_state(1)[0]) if seed is None else seed)


BFLOAT16_CPU_FLAGS = frozenset({"avx512_bf16", "amx_bf16"})
"""CPU flags (Linux's /proc/cpuinfo names) of instructions that multiply bfloat16 natively."""


def resolve_dtype_policy(policy: str, cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """`policy`, except "auto": mixed_bfloat16 where the CPU multiplies bfloat16 natively, else float32.

    Why: bfloat16 products made TD3's update loop 1.1-1.45x as fast on CPUs with AVX-512 BF16 (report seeds
    1000-1003) and 0.85x as fast on AVX2 ones, which convert every operand (README, DDPG and TD3). Read from
    `cpuinfo` (Linux); where it cannot be read, float32."""
    if policy != "auto":
        return policy
    try:
        lines = cpuinfo.read_text().splitlines()
    except OSError:
        return "float32"
    flags = next((line.partition(":")[2].split() for line in lines if line.startswith("flags")), [])
    return "mixed_bfloat16" if BFLOAT16_CPU_FLAGS.intersection(flags) else "float32"


def dense(
    units: int,
    activation: Any = None,
    gain: float | None = None,
    name: str | None = None,
    dtype: str | None = None,
    fan_in: int | None = None,
) -> Any:
    """A Dense layer with its own initialiser instance: orthogonal with `gain`, or Keras' default. A Keras 3
    initialiser instance without a seed repeats its values, so sharing one between layers of the same shape
    would start them identical; a fresh instance per layer draws its own seed. `dtype` is a Keras dtype policy
    such as "mixed_bfloat16" (None: the global one; float32 where a user's floatx of float64 made that
    float64). `fan_in` (the layer's input width) asks for PyTorch's default instead, weights and biases
    uniform in +-1/sqrt(fan_in): SB3's layers with ortho_init=False; `gain` is then unused.
    """
    if dtype is None and keras.config.dtype_policy().variable_dtype != "float32":
        dtype = "float32"  # a user's floatx of float64: the updates step float32 weights (mixed ones stay)
    init, bias = "glorot_uniform" if gain is None else keras.initializers.Orthogonal(gain=gain), "zeros"
    if fan_in is not None:
        bound = 1.0 / np.sqrt(fan_in)
        init, bias = (keras.initializers.RandomUniform(-bound, bound) for _ in range(2))
    return keras.layers.Dense(
        units, activation, kernel_initializer=init, bias_initializer=bias, name=name, dtype=dtype
    )


def dense_on(
    x: keras.KerasTensor,
    units: int,
    activation: Any = None,
    gain: float | None = None,
    name: str | None = None,
    torch_init: bool = False,
    dtype: str | None = None,
) -> keras.KerasTensor:
    """`dense` applied to `x`. With `torch_init`: PyTorch's default init, its fan-in read off x, no `gain`."""
    fan_in = int(x.shape[-1]) if torch_init else None
    return dense(units, activation, gain, name=name, dtype=dtype, fan_in=fan_in)(x)


def mlp(
    x: keras.KerasTensor,
    hidden: tuple[int, ...],
    activation: Any,
    gain: float | None = None,
    torch_init: bool = False,
) -> keras.KerasTensor:
    """Hidden layers `hidden_0`, `hidden_1`, ... of the given sizes and activation (`dense` for the rest)."""
    for i, units in enumerate(hidden):
        x = dense_on(x, units, activation, gain, name=f"hidden_{i}", torch_init=torch_init)
    return x


def check_model(
    model: Any,
    what: str,
    n_inputs: int,
    observations: gym.Space | None = None,
    logits: bool = False,
    output: tuple[int, ...] | None = None,
) -> None:
    """A keras.Model with `n_inputs` inputs and one output, so the agent can trace it; a first input taking
    `observations`, an `output` of that shape after the batch axis (each misfit named with the shape given);
    with `logits`, no softmax at the end (the agent applies it: a softmax of probabilities is another policy).
    A keras.Sequential made without a keras.Input has no inputs until it is first called: refused here with
    the fix named, rather than an AttributeError from deep inside the agent."""
    if not isinstance(model, keras.Model):
        raise TypeError(f"the {what} must be a keras.Model, got {type(model).__name__}")
    try:
        inputs, outputs = model.inputs, model.outputs
    except (AttributeError, ValueError):
        inputs = outputs = None
    if not inputs or not outputs:
        fix = "build it functionally, keras.Model(inputs, outputs), not as a subclass of keras.Model"
        if isinstance(model, keras.Sequential):
            fix = "start the keras.Sequential with keras.Input(shape=...)"
        raise ValueError(f"the {what} has no defined inputs: {fix}")
    if len(inputs) != n_inputs or len(outputs) != 1:
        expected = "[observations, actions]" if n_inputs == 2 else "the observations"
        raise ValueError(
            f"the {what} takes {len(inputs)} inputs and gives {len(outputs)} outputs; "
            f"expected {expected} in and one output"
        )
    if isinstance(getattr(model, "_outputs_struct", None), dict):  # its calls give the dict, not a tensor
        raise ValueError(f"the {what} gives a dict of one output: keras.Model(inputs, the tensor itself)")
    model_files.check_loadable(model, f"the {what}", classes=False)  # not at a save or a target's clone
    dtype = keras.backend.standardize_dtype(outputs[0].dtype)
    if dtype != "float32":  # the updates compute in float32: a mixed-precision model ends in a float32 layer
        raise ValueError(f"the {what} gives {dtype}; end it with a float32 layer (dtype='float32')")
    wide = [(w.path, keras.backend.standardize_dtype(w.dtype)) for w in model.trainable_weights]
    wide = [(path, dtype) for path, dtype in wide if dtype != "float32"]  # a mixed policy's are float32 too
    if wide:  # the updates and optimisers step float32 (a lookup's int64 count is not stepped)
        raise ValueError(
            f"the {what} has {wide[0][1]} weights ({wide[0][0]!r}): the agent steps float32 ones; give its "
            "layers dtype='float32' (or keras.config.set_floatx('float32'))"
        )
    if any(getattr(layer, "activity_regularizer", None) for layer in model_files.layers_of(model)):
        raise ValueError(f"the {what} has an activity_regularizer, which the updates do not add: remove it")
    if observations is not None:
        env_checks.check_observation_input(what, tuple(inputs[0].shape[1:]), observations)
    if output is not None and tuple(outputs[0].shape[1:]) != output:
        raise ValueError(f"the {what} outputs shape {tuple(outputs[0].shape)}, expected {(None, *output)}")
    last = model_files.producer(outputs[0])
    while isinstance(last, keras.Model):  # a nested model's own last layer
        if not hasattr(last, "outputs"):  # a subclass with its own call(): no graph to read or to save
            raise ValueError(f"the {what} holds a subclassed {type(last).__name__}: build it functionally")
        last = model_files.producer(last.outputs[0])
    if logits and (
        isinstance(last, keras.layers.Softmax)
        or getattr(last, "activation", None) is keras.activations.softmax
    ):
        raise ValueError(f"the {what} ends in a softmax: it must give logits (the agent applies the softmax)")


def penalty(model: keras.Model) -> tf.Tensor | float:
    """The model's weight regularisers summed, added to its loss as Keras's fit adds them (0: none)."""
    return tf.add_n(model.losses) if model.losses else 0.0


def with_last_features(model: keras.Model) -> keras.Model:
    """The same layers as `model`, giving [the features its last layer maps to its output, its output].

    gSDE draws its noise from the actor's last features; this model reads them in the same call that
    gives the mean, sharing the actor's weights."""
    last = model.layers[-1]
    if not isinstance(last.input, keras.KerasTensor) or len(last.input.shape) != 2:
        raise ValueError(f"the {model.name}'s last layer must map one feature vector to its output")
    inputs = model_files.inputs_of(model)
    return keras.Model(inputs, [last.input, model.outputs[0]], name=f"{model.name}_with_features")


# ---- optimisers and weights ----------------------------------------------------------------------------


TORCH_ADAM_EPSILON = 1e-8
"""torch.optim.Adam's default epsilon (SB3's DQN keeps it)."""


def torch_adam(learning_rate: float, global_clipnorm: float | None = None) -> keras.optimizers.Adam:
    """Keras' Adam marked to step as PyTorch's: epsilon 1e-8 added to the bias-corrected sqrt(v).

    Keras (TF's kernel) steps lr sqrt(1 - b2^t) / (1 - b1^t) m / (sqrt(v) + eps): its eps sits outside the
    bias correction, so in the first updates a gradient below about eps / sqrt(1 - b2^t) (3e-6 at the first
    step with Keras' 1e-7) moves its weight much less than a step of lr, where PyTorch moves every weight by
    about lr. The same kernel gives PyTorch's step with eps_t = 1e-8 sqrt(1 - b2^t), which `apply_gradients`
    passes for an optimiser made here (tests/test_optimizer.py: PyTorch's documented formula, to 1e-5).
    """
    adam = keras.optimizers.Adam(learning_rate, epsilon=TORCH_ADAM_EPSILON, global_clipnorm=global_clipnorm)
    adam.epsilon_inside_correction = True
    return adam


def _fusable_adam(optimizer: keras.optimizers.Optimizer) -> bool:
    """Plain Adam: nothing of Keras' apply() beyond the step itself and global-norm clipping."""
    o = optimizer
    extras = ("amsgrad", "use_ema", "clipnorm", "clipvalue", "weight_decay", "gradient_accumulation_steps")
    return (
        type(o) is keras.optimizers.Adam
        and o.built
        and not any(getattr(o, name, None) for name in extras)
        and getattr(o, "loss_scale_factor", None) in (None, 1.0)
    )


def apply_gradients(optimizer: keras.optimizers.Optimizer, grads: list[Any], variables: list[Any]) -> None:
    """`optimizer.apply_gradients`, with plain Adam run by TensorFlow's fused Adam kernel.

    Same arithmetic (Keras' Adam is TF's: lr sqrt(1 - b2^t) / (1 - b1^t) m / (sqrt(v) + eps)), on the
    optimiser's own slots and step count, so saves, loads and resumes see no difference. Why: Keras 3's Adam
    adds ~25 graph ops a variable; ActorCritic's first update on CartPole (tracing it) took 0.99 s with them
    and 0.60 s without (`bench/vs_sb3.py --only startup --baseline /tmp/old`, both trees in one run: the
    start-up table of bench/results.md at commit dee2166). Other optimisers go through Keras unchanged.
    """
    if not variables:  # a network frozen whole (trainable=False): nothing to step, but the count goes on
        optimizer.iterations.assign_add(1)  # (learning-rate decay and TD3's policy_delay read it)
        return
    torch_epsilon = getattr(optimizer, "epsilon_inside_correction", False)
    if not _fusable_adam(optimizer):
        if torch_epsilon:  # Keras' own step would put epsilon outside the bias correction
            raise RuntimeError("an Adam made by torch_adam must be built before its first step")
        optimizer.apply_gradients(zip(grads, variables, strict=True))
        return
    if optimizer.global_clipnorm:
        grads, _ = tf.clip_by_global_norm(grads, optimizer.global_clipnorm)
    step = tf.cast(optimizer.iterations + 1, tf.float32)
    learning_rate = tf.cast(optimizer.learning_rate, tf.float32)
    beta_1 = tf.constant(optimizer.beta_1, tf.float32)
    beta_2 = tf.constant(optimizer.beta_2, tf.float32)
    epsilon = tf.constant(optimizer.epsilon, tf.float32)
    beta_1_power, beta_2_power = tf.pow(beta_1, step), tf.pow(beta_2, step)  # once, for every variable
    if torch_epsilon:  # PyTorch's placement of epsilon (`torch_adam`)
        epsilon = epsilon * tf.sqrt(1.0 - beta_2_power)
    for grad, variable in zip(grads, variables, strict=True):
        index = optimizer._get_variable_index(variable)  # Keras' own slot variables for this weight
        tf.raw_ops.ResourceApplyAdam(
            var=variable.handle,
            m=optimizer._momentums[index].handle,
            v=optimizer._velocities[index].handle,
            beta1_power=beta_1_power,
            beta2_power=beta_2_power,
            lr=learning_rate,
            beta1=beta_1,
            beta2=beta_2,
            epsilon=epsilon,
            grad=tf.cast(grad, variable.dtype),
        )
        if getattr(variable, "constraint", None) is not None:  # as Keras' apply() does after the step
            variable.assign(variable.constraint(variable))
    optimizer.iterations.assign_add(1)


def copy_weights(source: keras.Model, target: keras.Model) -> None:
    """Copy every weight of `source` into `target`, checking they are the same network first."""
    src, dst = source.weights, target.weights
    if len(src) != len(dst) or any(tuple(a.shape) != tuple(b.shape) for a, b in zip(src, dst, strict=True)):
        raise ValueError(f"model {source.name!r} does not fit the network {target.name!r}")
    for a, b in zip(src, dst, strict=True):
        b.assign(a)


def clone_network(model: keras.Model) -> keras.Model:
    """`keras.models.clone_model`, with a lookup layer's vocabulary, which is not among its weights."""
    clone = keras.models.clone_model(model)
    for layer, copy in zip(_all_layers(model), _all_layers(clone), strict=True):
        if hasattr(layer, "get_vocabulary") and layer.built:  # IntegerLookup, StringLookup, ...
            copy.set_vocabulary(layer.get_vocabulary())
    return clone


def finalize_weights(model: keras.Model) -> None:
    """What a preprocessing layer computes from its weights once they are set (Normalization's mean and
    variance, used as constants): assigning its variables, as a target network's copy does, skips it."""
    for layer in _all_layers(model):
        if hasattr(layer, "finalize_state") and layer.built:
            layer.finalize_state()


def _all_layers(model: keras.Model) -> list[keras.layers.Layer]:
    return list(model._flatten_layers(include_self=False, recursive=True))


def polyak_update(source: list[Any], target: list[Any], tau: float) -> None:
    """target <- tau * source + (1 - tau) * target, variable by variable (tau = 1 copies)."""
    for s, t in zip(source, target, strict=True):
        t.assign(s if tau == 1.0 else tau * s + (1.0 - tau) * t)


def select(values: tf.Tensor, indices: tf.Tensor) -> tf.Tensor:
    """values[i, indices[i]] for every row i: Q(s, a) of the actions taken or of Double DQN's a*, log pi(a|s).

    A one-hot mask, not `tf.gather(..., batch_dims=1)`: the same numbers (adding zeros is exact) and the
    same gradient, but gather's gradient took about 0.1 s of tracing the ActorCritic's first update on
    CartPole (0.51 against 0.38 s for the first learn() with this and `gae_advantages(unstack=)`)."""
    mask = tf.one_hot(indices, int(values.shape[-1]), dtype=values.dtype)
    return tf.reduce_sum(mask * values, axis=-1)


def check_finite(step: int, **values: tf.Tensor | np.ndarray | float) -> None:
    """Stop training on a non-finite loss, gradient norm or weight, naming the step and the quantity."""
    for name, value in values.items():
        finite = math.isfinite(value) if isinstance(value, float) else np.all(np.isfinite(np.asarray(value)))
        if not finite:
            raise FloatingPointError(f"non-finite {name} at step {step}: training stopped")

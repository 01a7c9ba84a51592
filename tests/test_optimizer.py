"""The update graph's speed-ups compute exactly what they replace: plain Adam through TF's fused kernel
steps like Keras' Adam (networks.apply_gradients), and the one-hot `networks.select` gives gather's values
and gradients bit for bit."""

from __future__ import annotations

import keras
import numpy as np
import pytest
import tensorflow as tf

from agents.deep import networks

SHAPES = [(3, 4), (4,), (4, 1)]


def run(optimizer: keras.optimizers.Optimizer, fused: bool, steps: int = 6) -> list[np.ndarray]:
    """`steps` traced updates of a small least-squares problem; the learning rate halves after step 3."""
    rng = np.random.default_rng(7)
    variables = [keras.Variable(rng.normal(size=s).astype(np.float32)) for s in SHAPES]
    optimizer.build(variables)
    x = tf.constant(rng.normal(size=(8, 3)).astype(np.float32))
    y = tf.constant(rng.normal(size=(8, 1)).astype(np.float32))

    @tf.function(autograph=False)
    def update() -> None:
        with tf.GradientTape() as tape:
            hidden = tf.tanh(x @ variables[0] + variables[1])
            # x 50: big gradients, so that the clipped case clips
            loss = tf.reduce_mean(tf.square(hidden @ variables[2] - y)) * 50.0
        grads = tape.gradient(loss, variables)
        if fused:
            networks.apply_gradients(optimizer, grads, variables)
        else:
            optimizer.apply_gradients(zip(grads, variables, strict=True))

    for step in range(steps):
        if step == 3:
            optimizer.learning_rate.assign(optimizer.learning_rate * 0.5)
        update()
    assert int(optimizer.iterations.numpy()) == steps
    return [v.numpy() for v in variables] + [s.numpy() for s in optimizer.variables[2:]]


@pytest.mark.parametrize(
    "make",
    [
        lambda: keras.optimizers.Adam(0.01),
        lambda: keras.optimizers.Adam(0.003, epsilon=1e-5, global_clipnorm=0.5),
        lambda: keras.optimizers.Adam(0.01, beta_1=0.5, beta_2=0.9, epsilon=1e-8),
        lambda: keras.optimizers.Adam(0.01, amsgrad=True),  # not fusable: Keras' own path
        lambda: keras.optimizers.RMSprop(0.01, rho=0.99, epsilon=1e-5),
    ],
    ids=["adam", "adam-clipped", "adam-betas", "amsgrad", "rmsprop"],
)
def test_the_fused_step_equals_keras_own(make) -> None:
    keras_way, fused_way = run(make(), fused=False), run(make(), fused=True)
    assert len(keras_way) == len(fused_way) > len(SHAPES)  # the weights and every slot of the optimiser
    for a, b in zip(keras_way, fused_way, strict=True):  # to float32 rounding (the kernel's order of ops)
        np.testing.assert_allclose(b, a, rtol=1e-4, atol=1e-5 * max(1.0, float(np.abs(a).max())))
    assert not np.allclose(keras_way[0], run(make(), fused=True, steps=0)[0])  # the steps moved the weights


def test_select_gives_gathers_values_and_gradients_bit_for_bit():
    rng = np.random.default_rng(3)
    values = tf.constant(rng.normal(scale=50.0, size=(64, 5)).astype(np.float32))
    indices = tf.constant(rng.integers(0, 5, size=64))
    weights = tf.constant(rng.normal(size=64).astype(np.float32))

    @tf.function(autograph=False)
    def both(x: tf.Tensor) -> list[tf.Tensor]:
        with tf.GradientTape(persistent=True) as tape:
            tape.watch(x)
            picked = networks.select(tf.nn.log_softmax(x), indices)
            gathered = tf.gather(tf.nn.log_softmax(x), indices, batch_dims=1)
            loss_picked, loss_gathered = (tf.reduce_sum(weights * v) for v in (picked, gathered))
        return [picked, gathered, tape.gradient(loss_picked, x), tape.gradient(loss_gathered, x)]

    picked, gathered, grad_picked, grad_gathered = (t.numpy() for t in both(values))
    assert picked.shape == (64,)
    np.testing.assert_array_equal(picked, gathered)
    np.testing.assert_array_equal(grad_picked, grad_gathered)
    assert np.count_nonzero(grad_picked) > 64  # log_softmax spreads it over every logit of a row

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


def torch_adam_reference(grads: list[np.ndarray], lr: float, eps: float = 1e-8) -> np.ndarray:
    """The weight after each step of PyTorch's documented Adam (betas 0.9, 0.999), from 0, in float64:
    m_hat = m / (1 - b1^t), v_hat = v / (1 - b2^t), w -= lr m_hat / (sqrt(v_hat) + eps)."""
    w, m, v, out = 0.0, 0.0, 0.0, []
    for t, g in enumerate(grads, start=1):
        m, v = 0.9 * m + 0.1 * g, 0.999 * v + 0.001 * g * g
        w -= lr * (m / (1 - 0.9**t)) / (np.sqrt(v / (1 - 0.999**t)) + eps)
        out.append(w)
    return np.asarray(out)


def test_torch_adam_steps_as_pytorch_where_keras_adam_damps_small_gradients() -> None:
    """Gradients of 1e-1 down to 1e-7 (a weight each), three steps: PyTorch moves every weight by about lr
    at first, Keras' Adam (epsilon outside the bias correction) all but freezes the smallest."""
    scales = np.array([1e-1, 1e-3, 1e-5, 1e-6, 1e-7], np.float32)
    signs = np.array([[1, -1, 1, 1, -1], [1, 1, -1, 1, 1], [-1, 1, 1, 1, -1]], np.float32)

    def steps(optimizer: keras.optimizers.Optimizer) -> np.ndarray:
        weight = keras.Variable(np.zeros(5, np.float32))
        optimizer.build([weight])
        step = tf.function(lambda g: networks.apply_gradients(optimizer, [g], [weight]), autograph=False)
        out = []
        for row in signs:
            step(tf.constant(row * scales))
            out.append(weight.numpy().copy())
        return np.asarray(out)

    expected = np.stack([torch_adam_reference(list(signs[:, i] * scales[i]), 0.01) for i in range(5)], 1)
    np.testing.assert_allclose(steps(networks.torch_adam(0.01)), expected, rtol=1e-5, atol=1e-8)
    keras_steps = steps(keras.optimizers.Adam(0.01))
    np.testing.assert_allclose(keras_steps[:, 0], expected[:, 0], rtol=1e-3)  # a 1e-1 gradient: the same
    assert abs(keras_steps[0, 4]) < 0.05 * abs(expected[0, 4])  # a 1e-7 gradient: about 3 % of torch's step


def test_a_torch_adam_refuses_keras_own_step() -> None:
    weight = keras.Variable(np.zeros(2, np.float32))
    with pytest.raises(RuntimeError, match="torch_adam must be built"):
        networks.apply_gradients(networks.torch_adam(0.01), [tf.ones(2)], [weight])

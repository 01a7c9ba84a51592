"""Our DQN update against SB3's on the same weights and minibatches: how far apart the weights end up.

    python bench/dqn_step_vs_sb3.py [--env MountainCar-v0] [--blocks 5] [--seed 1000] [--keras-adam]

Builds our DQN with the env's preset (`torch_adam=True` unless --keras-adam) and SB3's DQN with rl-zoo3's
hyperparameters (zoo.py), copies our initial weights into SB3's online and target networks, then feeds both
the same made-up minibatches: one block of `gradient_steps` x `batch_size` transitions per line, our traced
update against SB3's `DQN.train` (its replay buffer's `sample` returns our minibatches in order). Prints,
after each block, the largest weight gap between the two against the largest move from the start. A run by
hand (issue 15's DQN rows; it needs the bench extra's torch and SB3).
"""

from __future__ import annotations

import argparse

import numpy as np


def torch_weights(net: object) -> list[np.ndarray]:
    """A torch MLP's Linear weights in Keras' layout (kernel = weight.T), layer by layer."""
    import torch

    out = []
    for linear in (m for m in net.modules() if isinstance(m, torch.nn.Linear)):
        out += [linear.weight.detach().numpy().T, linear.bias.detach().numpy()]
    return out


def set_torch_weights(net: object, arrays: list[np.ndarray]) -> None:
    import torch

    linears = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    for i, linear in enumerate(linears):
        linear.weight.data = torch.tensor(arrays[2 * i].T.copy())
        linear.bias.data = torch.tensor(arrays[2 * i + 1].copy())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="MountainCar-v0", help="a DQN preset's env with Box observations")
    parser.add_argument("--blocks", type=int, default=5)
    parser.add_argument("--seed", type=int, default=1000, help="both agents' seed and the minibatches'")
    parser.add_argument("--keras-adam", action="store_true", help="our default Adam instead of torch_adam")
    args = parser.parse_args()

    import tensorflow as tf
    import torch
    import zoo
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.type_aliases import ReplayBufferSamples

    from agents import make_agent

    torch.set_num_threads(1)
    ours = make_agent("dqn", args.env, seed=args.seed, torch_adam=not args.keras_adam)
    sb3, _ = zoo.sb3_model("dqn", args.env, seed=args.seed)
    sb3.set_logger(configure(None, []))
    sb3._current_progress_remaining = 1.0
    start = [w.numpy() for w in ours.q_network.weights]
    set_torch_weights(sb3.q_net, start)
    set_torch_weights(sb3.q_net_target, start)
    for online, target in zip(ours.q_network.weights, ours.target_networks["q_network"].weights, strict=True):
        target.assign(online)

    c, rng = ours.config, np.random.default_rng(args.seed)
    space = ours.observation_space  # its range, an unbounded side cut at +-3
    low, high = np.clip(space.low, -3.0, 3.0), np.clip(space.high, -3.0, 3.0)
    block = (c.gradient_steps, c.batch_size)
    obs = rng.uniform(low, high, (*block, *space.shape)).astype(np.float32)
    next_obs = (obs + rng.normal(0, 0.01, obs.shape)).astype(np.float32)
    actions = rng.integers(0, ours.n_actions, block).astype(np.int32)
    rewards = -np.ones(block, np.float32)
    terminated = (rng.random(block) < 0.05).astype(np.float32)
    minibatches = [
        ReplayBufferSamples(
            torch.tensor(obs[i]),
            torch.tensor(actions[i][:, None].astype(np.int64)),
            torch.tensor(next_obs[i]),
            torch.tensor(terminated[i][:, None]),
            torch.tensor(rewards[i][:, None]),
        )
        for i in range(c.gradient_steps)
    ]
    adam = "Keras' Adam" if args.keras_adam else "torch_adam"
    print(f"{args.env}, our preset with {adam}; blocks of {block[0]} x {block[1]}; seed {args.seed}")
    for k in range(args.blocks):
        feed = iter(minibatches)
        sb3.replay_buffer.sample = lambda batch_size, env=None, feed=feed: next(feed)
        result = ours._update(*(tf.constant(x) for x in (obs, actions, rewards, next_obs, terminated)))
        sb3.train(gradient_steps=c.gradient_steps, batch_size=c.batch_size)
        mine = [w.numpy() for w in ours.q_network.weights]
        gap = max(float(np.abs(a - b).max()) for a, b in zip(mine, torch_weights(sb3.q_net), strict=True))
        moved = max(float(np.abs(a - b).max()) for a, b in zip(mine, start, strict=True))
        loss = float(result["loss"])
        print(f"block {k + 1}: our loss {loss:.5f}, largest weight gap {gap:.2e}, largest move {moved:.2e}")


if __name__ == "__main__":
    main()

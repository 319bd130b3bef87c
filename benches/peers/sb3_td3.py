"""Stable-Baselines3 peer of `crossnorm bench train`.

A real TD3 training run on a gymnasium env with SB3's TD3 (one gradient update per env
step, policy delay 2, target smoothing 0.2 clipped at 0.5, Gaussian exploration noise
0.1, Polyak tau 0.005) at the given network sizes and batch: `--start` uniformly random
steps first, then `--steps` training steps, which are timed. No evaluation.

usage: python sb3_td3.py [--env Walker2d-v5] [--steps N] [--start N] [--hidden 256,256]
                         [--batch-size B] [--lr 3e-4] [--threads T] [--seed S]
prints one line: env_steps_per_second X
"""
import argparse
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import TD3
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import NormalActionNoise

p = argparse.ArgumentParser()
p.add_argument("--env", default="Walker2d-v5")
p.add_argument("--steps", type=int, default=5000)
p.add_argument("--start", type=int, default=1000)
p.add_argument("--hidden", default="256,256")
p.add_argument("--batch-size", type=int, default=256)
p.add_argument("--lr", type=float, default=3e-4)
p.add_argument("--threads", type=int, default=1)
p.add_argument("--seed", type=int, default=0)
args = p.parse_args()

torch.set_num_threads(args.threads)
hidden = [int(h) for h in args.hidden.split(",")]


class Clock(BaseCallback):
    """Notes the time when the random phase ends (the first training step)."""

    def __init__(self, start):
        super().__init__()
        self.start, self.t0 = start, None

    def _on_step(self):
        if self.t0 is None and self.num_timesteps >= self.start:
            self.t0 = time.perf_counter()
        return True


env = gym.make(args.env)
act_dim = env.action_space.shape[0]
model = TD3(
    "MlpPolicy",
    env,
    learning_rate=args.lr,
    buffer_size=args.start + args.steps,
    learning_starts=args.start,
    batch_size=args.batch_size,
    train_freq=1,
    gradient_steps=1,
    action_noise=NormalActionNoise(np.zeros(act_dim), 0.1 * np.ones(act_dim)),
    policy_kwargs={"net_arch": hidden},
    seed=args.seed,
    device="cpu",
    verbose=0,
)
clock = Clock(args.start)
model.learn(total_timesteps=args.start + args.steps, callback=clock)
elapsed = time.perf_counter() - clock.t0
print(f"env_steps_per_second {args.steps / elapsed:.1f}")

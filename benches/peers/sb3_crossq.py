"""sb3-contrib peer of the `crossq*` presets: `sb3_contrib.CrossQ` with their settings.

The settings of `crossnorm presets crossq-256` (and of `crossq`, `crossq-1024` with
`--critic-hidden`): actor 256-256 and critics W-W, ReLU, BatchRenorm in actor and
critics (momentum 0.01, eps 1e-3, plain batch statistics for the first `--renorm-start`
train-mode passes of each layer, then renormalization with r_max 3, d_max 5), Adam lr
1e-3 with betas (0.5, 0.999) for actor and critics (sb3-contrib's default betas for
CrossQ), the temperature's Adam with default betas at the same lr, policy delay 3,
batch 256, gamma 0.99, automatic entropy from alpha = 1 towards -|A|, `--start`
uniformly random steps before learning (`learning_starts`), then one update per env
step; no target networks (CrossQ has none), replay 10^6.

sb3-contrib's BatchRenorm renormalizes once its pass counter (before the pass) exceeds
`renorm_warmup_steps`; CrossQ's code once it reaches its 100 000. The script passes
`renorm_warmup_steps = renorm_start - 1`, so that both count the same plain passes.

Two modes:

* `--out DIR`: a learning run with crossnorm's evaluation protocol (evaluation at step 0
  and after every `--eval-every` env steps, the update of that step done: `--eval-episodes`
  deterministic episodes on a second env whose first reset of every evaluation is
  seeded seed + 100; mean and population std of the return). Writes DIR/config.json
  (`env`, `seed`, `steps`, `start_steps`, `config.preset` = `--name`, the settings and the
  library versions), DIR/evaluations.csv (`step,mean_return,std_return`, rewritten after
  every evaluation) and, at the end, DIR/finished (the step count): the layout of a
  `crossnorm train` run directory, so `crossnorm report` and `plot curves` read it.
* without `--out`: `--start` random steps, then `--steps` training steps, which are
  timed (the peer of `crossnorm bench train`); prints `env_steps_per_second X`.

usage: python sb3_crossq.py [--env Hopper-v5] [--steps N] [--start N]
                            [--actor-hidden 256,256] [--critic-hidden 256,256]
                            [--batch-size 256] [--lr 1e-3] [--beta1 0.5] [--beta2 0.999]
                            [--policy-delay 3] [--renorm-start 100000] [--threads T]
                            [--seed S] [--out DIR --name sb3-crossq-256
                             --eval-every 5000 --eval-episodes 10]
"""
import argparse
import json
import os
import sys
import time

import gymnasium as gym
import numpy as np
import torch
import sb3_contrib
import stable_baselines3
from sb3_contrib import CrossQ
from stable_baselines3.common.callbacks import BaseCallback


def fail(message):
    """Bad input: one line on stderr, exit code 2 (as crossnorm and argparse)."""
    print(f"sb3_crossq.py: {message}", file=sys.stderr)
    sys.exit(2)


def widths(text, flag):
    try:
        w = [int(h) for h in text.split(",")]
    except ValueError:
        w = []
    if not w or min(w) <= 0:
        fail(f"{flag}: value `{text}` is invalid, expected positive widths, comma-separated")
    return w


p = argparse.ArgumentParser()
p.add_argument("--env", default="Hopper-v5")
p.add_argument("--steps", type=int, default=5000)
p.add_argument("--start", type=int, default=5000)
p.add_argument("--actor-hidden", default="256,256")
p.add_argument("--critic-hidden", default="256,256")
p.add_argument("--batch-size", type=int, default=256)
p.add_argument("--lr", type=float, default=1e-3)
p.add_argument("--beta1", type=float, default=0.5)
p.add_argument("--beta2", type=float, default=0.999)
p.add_argument("--policy-delay", type=int, default=3)
p.add_argument("--renorm-start", type=int, default=100_000)
p.add_argument("--gamma", type=float, default=0.99)
p.add_argument("--threads", type=int, default=1)
p.add_argument("--seed", type=int, default=0)
p.add_argument("--out")
p.add_argument("--name", default="sb3-crossq-256")
p.add_argument("--eval-every", type=int, default=5000)
p.add_argument("--eval-episodes", type=int, default=10)
args = p.parse_args()
for flag, v in [("--steps", args.steps), ("--batch-size", args.batch_size),
                ("--policy-delay", args.policy_delay), ("--renorm-start", args.renorm_start),
                ("--threads", args.threads), ("--eval-every", args.eval_every),
                ("--eval-episodes", args.eval_episodes)]:
    if v <= 0:
        fail(f"{flag}: value {v} is invalid, expected a positive integer")
if args.start < 0:
    fail(f"--start: value {args.start} is invalid, expected an integer >= 0")

torch.set_num_threads(args.threads)
actor_hidden = widths(args.actor_hidden, "--actor-hidden")
critic_hidden = widths(args.critic_hidden, "--critic-hidden")

env = gym.make(args.env)
# The peer's total: in the learning mode `--steps` is the run's length (random steps
# included, as crossnorm train's --steps); in the timing mode the timed part after them.
total = args.steps if args.out else args.start + args.steps
settings = {
    "algo": "sb3_contrib.CrossQ",
    "actor_hidden": actor_hidden,
    "critic_hidden": critic_hidden,
    "learning_rate": args.lr,
    "adam_betas": [args.beta1, args.beta2],
    "batch_size": args.batch_size,
    "gamma": args.gamma,
    "policy_delay": args.policy_delay,
    "batch_norm_momentum": 0.01,
    "batch_norm_eps": 1e-3,
    "renorm_start": args.renorm_start,
    "renorm_warmup_steps": args.renorm_start - 1,
    "ent_coef": "auto",
    "learning_starts": args.start,
    "buffer_size": 1_000_000,
    "eval_every": args.eval_every,
    "eval_episodes": args.eval_episodes,
}
model = CrossQ(
    "MlpPolicy",
    env,
    learning_rate=args.lr,
    buffer_size=min(1_000_000, max(total, 1)),
    learning_starts=args.start,
    batch_size=args.batch_size,
    gamma=args.gamma,
    train_freq=1,
    gradient_steps=1,
    policy_delay=args.policy_delay,
    ent_coef="auto",
    policy_kwargs={
        "net_arch": {"pi": actor_hidden, "qf": critic_hidden},
        "batch_norm": True,
        "batch_norm_momentum": 0.01,
        "batch_norm_eps": 1e-3,
        "renorm_warmup_steps": args.renorm_start - 1,
        "optimizer_kwargs": {"betas": (args.beta1, args.beta2)},
    },
    seed=args.seed,
    device="cpu",
    verbose=0,
)


def write_atomic(path, text):
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class Evaluations(BaseCallback):
    """crossnorm's protocol: at step 0 and after every `eval_every` env steps (once the
    update of that step is done: at the start of the next rollout, or after `learn`)."""

    def __init__(self, out, every, episodes, seed):
        super().__init__()
        self.out, self.every, self.episodes = out, every, episodes
        self.eval_env = gym.make(args.env)
        self.seed = seed + 100
        self.rows = []

    def evaluate(self, step):
        returns = []
        for episode in range(self.episodes):
            obs, _ = self.eval_env.reset(seed=self.seed if episode == 0 else None)
            total, done = 0.0, False
            while not done:
                action, _ = self.model.predict(obs, deterministic=True)
                obs, reward, terminated, truncated, _ = self.eval_env.step(action)
                total += float(reward)
                done = terminated or truncated
            returns.append(total)
        r = np.array(returns, dtype=np.float64)
        self.rows.append((step, float(r.mean()), float(r.std())))
        text = "step,mean_return,std_return\n" + "".join(
            f"{s},{m!r},{d!r}\n" for s, m, d in self.rows
        )
        write_atomic(os.path.join(self.out, "evaluations.csv"), text)

    def maybe_evaluate(self):
        step = self.model.num_timesteps
        if step % self.every == 0 and (not self.rows or self.rows[-1][0] != step):
            self.evaluate(step)

    def _on_rollout_start(self):
        self.maybe_evaluate()

    def _on_step(self):
        return True


class Clock(BaseCallback):
    """Notes the time when the random phase ends (the first training step)."""

    def __init__(self, start):
        super().__init__()
        self.start, self.t0 = start, None

    def _on_step(self):
        if self.t0 is None and self.num_timesteps >= self.start:
            self.t0 = time.perf_counter()
        return True


if args.out:
    os.makedirs(args.out, exist_ok=True)
    for f in ["config.json", "evaluations.csv", "finished", "checkpoint.bin", "log.csv"]:
        if os.path.exists(os.path.join(args.out, f)):
            fail(f"--out {args.out}: already holds a run ({f}); use another --out")
    config = {
        "env": args.env,
        "seed": args.seed,
        "steps": args.steps,
        "start_steps": args.start,
        "config": {"preset": args.name, **settings},
        "peer": {
            "script": "benches/peers/sb3_crossq.py",
            "sb3_contrib": sb3_contrib.__version__,
            "stable_baselines3": stable_baselines3.__version__,
            "torch": torch.__version__,
            "gymnasium": gym.__version__,
            "threads": args.threads,
        },
    }
    write_atomic(os.path.join(args.out, "config.json"), json.dumps(config, indent=2) + "\n")
    evals = Evaluations(args.out, args.eval_every, args.eval_episodes, args.seed)
    evals.init_callback(model)
    evals.evaluate(0)
    model.learn(total_timesteps=args.steps, callback=evals)
    evals.maybe_evaluate()
    write_atomic(os.path.join(args.out, "finished"), f"{args.steps}\n")
else:
    clock = Clock(args.start)
    model.learn(total_timesteps=total, callback=clock)
    elapsed = time.perf_counter() - clock.t0
    print(f"env_steps_per_second {args.steps / elapsed:.1f}")

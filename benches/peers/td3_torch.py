"""PyTorch peer of `crossnorm bench update`.

Times the gradient update of Fujimoto et al.'s TD3.py (twin critics on cat(s, a), target
policy smoothing N(0, 0.2) clipped at 0.5, policy delay 2, Polyak tau 0.005) or of its
OurDDPG.py (one critic, actor and targets updated every step), with Adam 3e-4, on
synthetic data of Walker2d's sizes (obs 17, action 6, 100 000 transitions): the same
work that `crossnorm bench update` times for the `td3` and `ddpg` presets.

usage: python td3_torch.py [--updates U] [--threads T] [--hidden 256,256]
                           [--batch-size B] [--algo td3|ddpg]
prints one line: updates_per_second X
"""
import argparse
import copy
import time

import torch
import torch.nn.functional as F
from torch import nn

p = argparse.ArgumentParser()
p.add_argument("--updates", type=int, default=2000)
p.add_argument("--warmup", type=int, default=200)
p.add_argument("--threads", type=int, default=2)
p.add_argument("--hidden", default="256,256")
p.add_argument("--batch-size", type=int, default=256)
p.add_argument("--algo", choices=["td3", "ddpg"], default="td3")
args = p.parse_args()

torch.set_num_threads(args.threads)
torch.manual_seed(0)
OBS, ACT, SIZE = 17, 6, 100_000
hidden = [int(h) for h in args.hidden.split(",")]


def mlp(sizes, out_tanh=False):
    layers = []
    for k, (i, o) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(i, o))
        if k < len(sizes) - 2:
            layers.append(nn.ReLU())
    if out_tanh:
        layers.append(nn.Tanh())
    return nn.Sequential(*layers)


twin = args.algo == "td3"
actor = mlp([OBS, *hidden, ACT], out_tanh=True)
critics = nn.ModuleList(mlp([OBS + ACT, *hidden, 1]) for _ in range(2 if twin else 1))
actor_target, critics_target = copy.deepcopy(actor), copy.deepcopy(critics)
actor_opt = torch.optim.Adam(actor.parameters(), lr=3e-4)
critic_opt = torch.optim.Adam(critics.parameters(), lr=3e-4)

store = {
    "s": torch.randn(SIZE, OBS),
    "a": torch.rand(SIZE, ACT) * 2 - 1,
    "r": torch.randn(SIZE, 1),
    "s2": torch.randn(SIZE, OBS),
    "nd": torch.ones(SIZE, 1),
}
gamma, tau = 0.99, 0.005


def soft_update():
    with torch.no_grad():
        for net, target in ((critics, critics_target), (actor, actor_target)):
            for p_, t in zip(net.parameters(), target.parameters()):
                t.lerp_(p_, tau)


def update(k):
    idx = torch.randint(0, SIZE, (args.batch_size,))
    s, a, r, s2, nd = (store[key][idx] for key in ("s", "a", "r", "s2", "nd"))
    with torch.no_grad():
        a2 = actor_target(s2)
        if twin:
            a2 = (a2 + (0.2 * torch.randn_like(a2)).clamp(-0.5, 0.5)).clamp(-1, 1)
        sa2 = torch.cat([s2, a2], 1)
        q_next = torch.min(*(c(sa2) for c in critics_target)) if twin else critics_target[0](sa2)
        y = r + gamma * nd * q_next
    sa = torch.cat([s, a], 1)
    loss = sum(F.mse_loss(c(sa), y) for c in critics)
    critic_opt.zero_grad()
    loss.backward()
    critic_opt.step()
    if not twin or k % 2 == 0:
        actor_loss = -critics[0](torch.cat([s, actor(s)], 1)).mean()
        actor_opt.zero_grad()
        actor_loss.backward()
        actor_opt.step()
        soft_update()


for k in range(args.warmup):
    update(k)
start = time.perf_counter()
for k in range(args.updates):
    update(k)
print(f"updates_per_second {args.updates / (time.perf_counter() - start):.1f}")

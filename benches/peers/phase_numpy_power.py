"""NumPy peer of `crossnorm bench phase`.

Baird's counterexample (7 states, 8 features, uniform state weights, every transition
to state 7, gamma 0.99, step size 1e-3, theta0 = (1, 1, 1, 1, 1, 1, 10, 1)) over an
N x N grid of the normalization weights alpha, beta in [-1, 2], solved as a NumPy user
would: for every pixel the expected TD(0) iteration matrix M = I + eta * A of the
centred features is raised to the power T with numpy.linalg.matrix_power (repeated
squaring, float64, batched over the grid), and the mean |value| after T updates taken.
Divergent pixels may overflow to inf; that is part of the work, not an error.

usage: python phase_numpy_power.py [N] [T]
prints one line: compute_seconds S
"""
import sys
import time

import numpy as np

n = int(sys.argv[1]) if len(sys.argv) > 1 else 201
iters = int(sys.argv[2]) if len(sys.argv) > 2 else 50_000
gamma, eta = 0.99, 1e-3

phi = np.zeros((7, 8))
phi[np.arange(6), np.arange(6)] = 2.0
phi[:6, 7] = 1.0
phi[6, 6], phi[6, 7] = 1.0, 2.0
weights = np.full(7, 1.0 / 7.0)
theta0 = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 10.0, 1.0])
phi_next = phi[6]  # every state moves to state 7

start = time.perf_counter()
axis = np.linspace(-1.0, 2.0, n)
beta, alpha = (g.reshape(-1) for g in np.meshgrid(axis, axis, indexing="ij"))
# Mean feature of the mixed batch: alpha * E_d[phi] + beta * phi(s').
centre = alpha[:, None] * (weights @ phi)[None, :] + beta[:, None] * phi_next[None, :]
cur = phi[None, :, :] - centre[:, None, :]  # (pixels, states, features)
nxt = phi_next[None, :] - centre  # (pixels, features)
a = np.einsum("psi,s,psj->pij", cur, weights, gamma * nxt[:, None, :] - cur)
step = np.eye(8)[None, :, :] + eta * a
with np.errstate(all="ignore"):
    power = np.linalg.matrix_power(step, iters)
    values = np.einsum("psi,pij,j->ps", cur, power, theta0)
    log_mean = np.log(np.abs(values).mean(axis=1)).reshape(n, n)
print(f"compute_seconds {time.perf_counter() - start:.4f}")

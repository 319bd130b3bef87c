"""NumPy peer of `crossnorm bench sampled`.

Minibatch TD(0) on Baird's counterexample (7 states, 8 features, uniform state weights,
every target transition to state 7, gamma 0.99, theta0 = (1, 1, 1, 1, 1, 1, 10, 1)) with
the recentering mean estimated from each minibatch (`crossnorm sampled --recenter batch`):
each update draws B rows i ~ d with replacement as their multinomial counts,
m = alpha * mean phi + beta * mean phi' of the minibatch, and takes the semi-gradient
step theta += eta * (1/B) sum_b delta_b (phi_b - m) with
delta = r + gamma (phi'_b - m) theta - (phi_b - m) theta. Written as a NumPy user would,
vectorized over the S seeds (one multinomial draw of shape (S, 7) per update, the
update as batched einsums), float64. The same loop as crossnorm's, not its bits: the
random streams differ.

usage: python sampled_numpy.py [S] [T] [B] [ALPHA] [BETA] [ETA]
prints: compute_seconds X, mdp_steps_per_second Y (S * T * B / X), ln_vbar_median Z
"""
import sys
import time

import numpy as np

seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 64
iters = int(sys.argv[2]) if len(sys.argv) > 2 else 2000
batch = int(sys.argv[3]) if len(sys.argv) > 3 else 256
alpha = float(sys.argv[4]) if len(sys.argv) > 4 else 0.5
beta = float(sys.argv[5]) if len(sys.argv) > 5 else 0.5
eta = float(sys.argv[6]) if len(sys.argv) > 6 else 1e-3
gamma = 0.99

phi = np.zeros((7, 8))
phi[np.arange(6), np.arange(6)] = 2.0
phi[:6, 7] = 1.0
phi[6, 6], phi[6, 7] = 1.0, 2.0
nxt = np.tile(phi[6], (7, 1))  # every target transition goes to state 7
d = np.full(7, 1.0 / 7.0)
r = np.zeros(7)
theta0 = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 10.0, 1.0])

rng = np.random.default_rng(0)
start = time.perf_counter()
theta = np.tile(theta0, (seeds, 1))  # (S, k)
with np.errstate(all="ignore"):
    for _ in range(iters):
        w = rng.multinomial(batch, d, size=seeds) / batch  # (S, n)
        m = alpha * (w @ phi) + beta * (w @ nxt)  # (S, k)
        ft = phi[None, :, :] - m[:, None, :]  # (S, n, k)
        fn = nxt[None, :, :] - m[:, None, :]
        v = np.einsum("snk,sk->sn", ft, theta)
        vn = np.einsum("snk,sk->sn", fn, theta)
        delta = w * (r[None, :] + gamma * vn - v)
        theta += eta * np.einsum("sn,snk->sk", delta, ft)
    m_exact = alpha * d @ phi + beta * d @ nxt
    ln_v = np.log(np.abs((phi - m_exact) @ theta.T).T @ d)
seconds = time.perf_counter() - start
print(f"compute_seconds {seconds:.4f}")
print(f"mdp_steps_per_second {seeds * iters * batch / seconds:.6g}")
print(f"ln_vbar_median {np.median(ln_v):.6f}")

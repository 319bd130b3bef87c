"""GEMM peer of `crossnorm bench update`: PyTorch's single-thread f32 GEMM rate.

Times C = A·B back to back on one thread, at 1024 × 1024 × 1024 and at a list of
shapes M×K×N (the update's layer products, as `bench update` passes them), and prints
the rates in GFLOP/s (2 flops per multiply-add). It is the ceiling that a
well-optimized BLAS (MKL or oneDNN, as PyTorch ships them) reaches on this CPU, next to
faer's rate that `bench update` measures itself.

usage: python gemm_torch.py [--shapes M,K,N;M,K,N;...] [--seconds S]
prints two lines: gemm_square_gflops X and gemm_shapes_gflops Y
"""
import argparse
import time

import torch

p = argparse.ArgumentParser()
p.add_argument("--shapes", default="")
p.add_argument("--seconds", type=float, default=1.0)
args = p.parse_args()
torch.set_num_threads(1)
torch.manual_seed(0)


def rate(shapes):
    mats = [(torch.rand(m, k), torch.rand(k, n), torch.empty(m, n)) for m, k, n in shapes]
    flops = sum(2.0 * m * k * n for m, k, n in shapes)

    def one_round():
        for a, b, c in mats:
            torch.mm(a, b, out=c)

    one_round()
    rounds, start = 0, time.perf_counter()
    while rounds < 3 or time.perf_counter() - start < args.seconds:
        one_round()
        rounds += 1
    return rounds * flops / (time.perf_counter() - start) / 1e9


shapes = [tuple(int(x) for x in s.split(",")) for s in args.shapes.split(";") if s]
print(f"gemm_square_gflops {rate([(1024, 1024, 1024)]):.1f}")
if shapes:
    print(f"gemm_shapes_gflops {rate(shapes):.1f}")

"""Generates the PyTorch reference values checked by tests/nn_golden.rs.

Run from the repository root with any Python that has torch:
    python tests/data/golden/gen_golden.py
Everything is float64, so the Rust f64 layers must agree to ~1e-12. Matrices are
written row-major as nested lists (rows = samples).
"""

import json
import os

import torch

torch.manual_seed(20190215)
torch.set_default_dtype(torch.float64)
OUT = os.path.dirname(os.path.abspath(__file__))


def tolist(t):
    return t.detach().tolist()


def batchnorm_case(momentum, affine, n=5, f=3, steps=3):
    bn = torch.nn.BatchNorm1d(f, eps=1e-5, momentum=momentum, affine=affine)
    if affine:
        with torch.no_grad():
            bn.weight.copy_(torch.randn(f))
            bn.bias.copy_(torch.randn(f))
    case = {
        "momentum": momentum,
        "eps": 1e-5,
        "affine": affine,
        "weight": tolist(bn.weight) if affine else [],
        "bias": tolist(bn.bias) if affine else [],
        "steps": [],
    }
    bn.train()
    for _ in range(steps):
        x = (torch.randn(n, f) * 2.0 + 1.5).requires_grad_(True)
        w = torch.randn(n, f)
        bn.zero_grad()
        y = bn(x)
        (w * y).sum().backward()
        case["steps"].append({
            "x": tolist(x),
            "w": tolist(w),
            "y": tolist(y),
            "running_mean": tolist(bn.running_mean),
            "running_var": tolist(bn.running_var),
            "grad_x": tolist(x.grad),
            "grad_weight": tolist(bn.weight.grad) if affine else [],
            "grad_bias": tolist(bn.bias.grad) if affine else [],
        })
    bn.eval()
    x = torch.randn(n, f) * 2.0 + 1.5
    case["eval"] = {"x": tolist(x), "y": tolist(bn(x))}
    return case


def layernorm_case(affine, n=4, f=5):
    ln = torch.nn.LayerNorm(f, eps=1e-5, elementwise_affine=affine)
    if affine:
        with torch.no_grad():
            ln.weight.copy_(torch.randn(f))
            ln.bias.copy_(torch.randn(f))
    x = (torch.randn(n, f) * 3.0 - 1.0).requires_grad_(True)
    w = torch.randn(n, f)
    y = ln(x)
    (w * y).sum().backward()
    return {
        "eps": 1e-5,
        "affine": affine,
        "weight": tolist(ln.weight) if affine else [],
        "bias": tolist(ln.bias) if affine else [],
        "x": tolist(x),
        "w": tolist(w),
        "y": tolist(y),
        "grad_x": tolist(x.grad),
        "grad_weight": tolist(ln.weight.grad) if affine else [],
        "grad_bias": tolist(ln.bias.grad) if affine else [],
    }


def optimizer_case(name, make, settings, steps=6):
    """A Linear(3, 2) fitted to fixed data with loss mean((x Wᵀ + b − t)²)."""
    lin = torch.nn.Linear(3, 2)
    x = torch.randn(8, 3)
    t = torch.randn(8, 2)
    opt = make(lin.parameters())
    case = {
        "optimizer": name,
        "settings": settings,
        "x": tolist(x),
        "target": tolist(t),
        # Flat [weight.flatten(), bias], the layout of crossnorm::nn::Linear.
        "initial": tolist(torch.cat([lin.weight.flatten(), lin.bias])),
        "params": [],
    }
    for _ in range(steps):
        opt.zero_grad()
        loss = ((lin(x) - t) ** 2).mean()
        loss.backward()
        opt.step()
        case["params"].append(tolist(torch.cat([lin.weight.flatten(), lin.bias])))
    return case


def main():
    with open(os.path.join(OUT, "batchnorm.json"), "w") as fh:
        json.dump([batchnorm_case(0.1, True), batchnorm_case(1.0, True), batchnorm_case(0.1, False)], fh, indent=1)
    with open(os.path.join(OUT, "layernorm.json"), "w") as fh:
        json.dump([layernorm_case(True), layernorm_case(False)], fh, indent=1)
    adam = {"lr": 0.01, "beta1": 0.9, "beta2": 0.999, "eps": 1e-8}
    adam_b = {"lr": 0.05, "beta1": 0.5, "beta2": 0.9, "eps": 1e-3}
    rms = {"lr": 0.01, "alpha": 0.99, "eps": 1e-8, "momentum": 0.0, "centered": False}
    rms_mc = {"lr": 0.005, "alpha": 0.9, "eps": 1e-6, "momentum": 0.9, "centered": True}
    cases = [
        optimizer_case("adam", lambda p: torch.optim.Adam(p, lr=0.01), adam),
        optimizer_case("adam", lambda p: torch.optim.Adam(p, lr=0.05, betas=(0.5, 0.9), eps=1e-3), adam_b),
        optimizer_case("rmsprop", lambda p: torch.optim.RMSprop(p, lr=0.01), rms),
        optimizer_case(
            "rmsprop",
            lambda p: torch.optim.RMSprop(p, lr=0.005, alpha=0.9, eps=1e-6, momentum=0.9, centered=True),
            rms_mc,
        ),
    ]
    with open(os.path.join(OUT, "optim.json"), "w") as fh:
        json.dump(cases, fh, indent=1)


if __name__ == "__main__":
    main()

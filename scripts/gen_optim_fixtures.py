#!/usr/bin/python3
"""Writes tests/fixtures/optim_adamw_onecycle.safetensors: a torch.optim.AdamW + OneCycleLR trajectory.

Run with Debian's interpreter (its python3-torch): /usr/bin/python3 scripts/gen_optim_fixtures.py

Problem: four parameters (a 2-D weight, a 1-D bias, a 1-D BatchNorm weight, a 3-D conv weight) in two param
groups (decay 0.05 / no decay) with per-group max_lr, the loss sum_p sum(w_p * (p - t_p)^2) + 0.1 * sum(p^4) and
30 steps of AdamW (torch defaults otherwise) and OneCycleLR(total_steps=30, cycle_momentum=True).

The closed loop runs in float64 (the C++ test recomputes the gradient from its own parameters). A float32
run is stored with the gradients torch used at every step, so the C++ f32 path can be checked open-loop.

Tensors (name = parameter name):
  <name>.init (shape), <name>.w, <name>.t : start values and the loss's weights/targets (f64)
  <name>.traj   (30, *shape) f64 : parameter after each step (closed loop)
  <name>.grad32 (30, *shape) f32 : gradient used at each step of the f32 run
  <name>.traj32 (30, *shape) f32 : parameter after each step of the f32 run
  lr (30, 2) f64 : each group's lr used by step s; beta1 (30, 2) f64 : each group's beta1 used by step s
The safetensors file is written by hand (struct + json + numpy bytes): the safetensors package is not on Debian.
"""
import json
import os
import struct

import numpy as np
import torch

STEPS = 30
MAX_LRS = [0.05, 0.03]
WEIGHT_DECAY = 0.05

SHAPES = [("layer.weight", (3, 4)), ("layer.bias", (3,)), ("bn.weight", (5,)), ("conv.weight", (2, 3, 2))]
DECAY = {"layer.weight", "conv.weight"}


def make_problem():
    g = torch.Generator().manual_seed(7)
    prob = {}
    for name, shape in SHAPES:
        init = torch.randn(shape, generator=g, dtype=torch.float64)
        w = torch.rand(shape, generator=g, dtype=torch.float64) * 2 + 0.1
        t = torch.randn(shape, generator=g, dtype=torch.float64)
        prob[name] = (init, w, t)
    return prob


def loss_fn(params, prob):
    total = 0
    for name, p in params.items():
        _, w, t = prob[name]
        w = w.to(p.dtype)
        t = t.to(p.dtype)
        total = total + (w * (p - t) ** 2).sum() + 0.1 * (p ** 4).sum()
    return total


def run(prob, dtype):
    params = {name: prob[name][0].clone().to(dtype).requires_grad_(True) for name, _ in SHAPES}
    groups = [
        {"params": [params[n] for n, _ in SHAPES if n in DECAY], "weight_decay": WEIGHT_DECAY},
        {"params": [params[n] for n, _ in SHAPES if n not in DECAY], "weight_decay": 0.0},
    ]
    opt = torch.optim.AdamW(groups, lr=1e-3, betas=(0.9, 0.999), eps=1e-8, foreach=False)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=MAX_LRS, total_steps=STEPS, pct_start=0.3,
                                                anneal_strategy="cos", cycle_momentum=True,
                                                base_momentum=0.85, max_momentum=0.95, div_factor=25.0,
                                                final_div_factor=1e4, three_phase=False)
    traj = {n: [] for n, _ in SHAPES}
    grads = {n: [] for n, _ in SHAPES}
    lrs, betas = [], []
    for _ in range(STEPS):
        opt.zero_grad()
        loss_fn(params, prob).backward()
        lrs.append([gr["lr"] for gr in opt.param_groups])
        betas.append([gr["betas"][0] for gr in opt.param_groups])
        for n, _ in SHAPES:
            grads[n].append(params[n].grad.detach().clone())
        opt.step()
        sched.step()
        for n, _ in SHAPES:
            traj[n].append(params[n].detach().clone())
    return traj, grads, np.array(lrs, dtype=np.float64), np.array(betas, dtype=np.float64)


def write_safetensors(path, tensors):
    header, blobs, offset = {}, [], 0
    names = {np.dtype(np.float64): "F64", np.dtype(np.float32): "F32"}
    for name in sorted(tensors):
        arr = np.ascontiguousarray(tensors[name])
        data = arr.astype(arr.dtype.newbyteorder("<")).tobytes()
        header[name] = {"dtype": names[arr.dtype], "shape": list(arr.shape),
                        "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    header["__metadata__"] = {"generator": "scripts/gen_optim_fixtures.py", "torch": torch.__version__}
    hbytes = json.dumps(header, separators=(",", ":")).encode()
    hbytes += b" " * ((8 - len(hbytes) % 8) % 8)
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(struct.pack("<Q", len(hbytes)))
        f.write(hbytes)
        for b in blobs:
            f.write(b)
    os.replace(tmp, path)


def main():
    prob = make_problem()
    traj64, _, lr64, beta64 = run(prob, torch.float64)
    traj32, grads32, lr32, beta32 = run(prob, torch.float32)
    assert np.array_equal(lr64, lr32) and np.array_equal(beta64, beta32)
    out = {"lr": lr64, "beta1": beta64}
    for name, _ in SHAPES:
        init, w, t = prob[name]
        out[name + ".init"] = init.numpy()
        out[name + ".w"] = w.numpy()
        out[name + ".t"] = t.numpy()
        out[name + ".traj"] = torch.stack(traj64[name]).numpy()
        out[name + ".traj32"] = torch.stack(traj32[name]).numpy()
        out[name + ".grad32"] = torch.stack(grads32[name]).numpy()
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    path = os.path.join(root, "tests", "fixtures", "optim_adamw_onecycle.safetensors")
    write_safetensors(path, out)
    print("wrote", path, "lr[0..2] =", lr64[:3, 0], "final params of layer.bias =", out["layer.bias.traj"][-1])


if __name__ == "__main__":
    main()

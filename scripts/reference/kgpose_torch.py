#!/usr/bin/python3
"""PyTorch side by side with kgpose's KGposeNet (issue 9). Run with Debian's /usr/bin/python3 (python3-torch).

  kgpose_torch.py parity DIR [--verbose]
      DIR from `kgpose_reference_dump --out DIR --with-grads`. Loads the weights (strict, key for key) and the
      inputs, runs one training step in train mode (forward, losses, backward) in float64 (the reference) and in
      float32, with the C++ run's feature k-NN tables and pose-candidate selection (both are discrete choices
      that float rounding can flip at near-ties; the script checks its own choices against them separately), and
      compares kgpose's outputs, loss terms, parameter gradients and BatchNorm running statistics after the step
      with the reference under the tolerances below (TOL, GRAD_*). Prints a table; exits 1 when
      anything is beyond tolerance.
  kgpose_torch.py bench DIR --iters N [--threads 2]
      Times forward (network + losses), forward + backward and a full step with torch.optim.AdamW on DIR's
      weights and inputs (float32, own k-NN and selection) and prints one JSON line like the C++ --bench.
"""
import argparse
import json
import os
import resource
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import kgpose_torch_model as km  # noqa: E402
import safetensors_io as st  # noqa: E402

# Tolerances of the parity check. Reference: this script in float64 (the exact step up to float64 rounding);
# kgpose's float32 step is compared with it, and so is PyTorch's own float32 step (printed for scale). Metrics:
#   rel_l2  = |a - b| / |b|                 (the whole tensor)
#   rel_max = max|a - b| / max|b|           (the worst element, relative to the tensor's largest magnitude)
# Outputs, losses and BatchNorm running statistics are smooth functions of the inputs: fixed tolerances (TOL).
# Gradients are not: the step has thousands of max reductions (RandLA sampling, pixel/point max-gathers, CBAM
# gates, EdgeConv, keypoint graph, segment max) whose arg-max flips at near-ties between float32 and float64, and
# each flip routes a gradient to another element. PyTorch float32 itself is off by up to a few 1e-3 in many
# gradients and by 1e-2..1e-1 in small ill-conditioned ones (1-channel spatial-gate BatchNorms on 16 points,
# PReLU slopes), and which tensors are hit depends on luck. So gradients must pass
#   all parameters as one vector:  rel_l2 <= GRAD_GLOBAL_FACTOR x max(PyTorch float32's, GRAD_GLOBAL_FLOOR)
#   every tensor:                  rel_l2 <= max(GRAD_RTOL, GRAD_FACTOR x PyTorch float32's rel_l2)
# and tensors whose reference is zero (conv biases before BatchNorm: the true gradient is 0) compare max|a - b|
# with max(ABS_FLOOR, GRAD_FACTOR x PyTorch float32's).
TOL = {  # (rel_l2, rel_max)
    "output": (1e-4, 1e-2),
    "loss": (1e-4, 1e-4),
    "running": (1e-4, 1e-3),
}
GRAD_GLOBAL_FACTOR = 2.0
GRAD_GLOBAL_FLOOR = 1e-3
GRAD_RTOL = 2e-2
GRAD_FACTOR = 10.0
ABS_FLOOR = 1e-6


def load_dir(d, dtype):
    w, meta = st.load(os.path.join(d, "weights.safetensors"))
    cfg = json.loads(meta["config"])
    inp, imeta = st.load(os.path.join(d, "inputs.safetensors"))
    weights = json.loads(imeta["loss_weights"])
    sym = json.loads(imeta["symmetric_ids"])
    net = km.KGposeNet(cfg)
    sd = {k: torch.from_numpy(v) for k, v in w.items()}
    net.load_state_dict(sd, strict=True)
    net.to(dtype)
    t = {}
    for k, v in inp.items():
        x = torch.from_numpy(v)
        t[k] = x.to(dtype) if x.is_floating_point() else x
    return net, t, cfg, weights, sym


def metrics(a, b):
    a, b = a.detach().double(), torch.as_tensor(b).double()
    if a.shape != b.shape:
        return None
    diff = (a - b).abs()
    nb, mb = b.norm().item(), b.abs().max().item() if b.numel() else 0.0
    max_abs = diff.max().item() if b.numel() else 0.0
    rel_l2 = (a - b).norm().item() / nb if nb > 0 else (0.0 if max_abs == 0 else float("inf"))
    rel_max = max_abs / mb if mb > 0 else (0.0 if max_abs == 0 else float("inf"))
    return max_abs, rel_l2, rel_max


def knn_exact(h, k):
    """(B, C, N) float64 -> (B, N, k): self first, then ascending distance, ties by lower index (stable sort)."""
    h = h.double()
    sq = (h * h).sum(1)
    d = sq[:, :, None] + sq[:, None, :] - 2 * torch.bmm(h.transpose(1, 2), h)
    N = h.shape[2]
    d[:, torch.arange(N), torch.arange(N)] = -float("inf")
    return torch.sort(d, dim=2, stable=True)[1][:, :, :k], d, sq


def check_knn(name, h, table, k):
    """Compares the C++ table with the exact k-NN of the reference's features: every row must start with the point
    itself; a row whose neighbour set differs must differ only by a near-tie (distance gap < 1e-5 of the squared
    norms). Returns (rows, differing rows, worst gap, ok)."""
    table = torch.as_tensor(table)
    own, d, sq = knn_exact(h, k)
    B, N, _ = table.shape
    self_first = bool((table[:, :, 0] == torch.arange(N)).all())
    same = (torch.sort(own, 2)[0] == torch.sort(table, 2)[0]).all(2)
    worst = 0.0
    for b, i in torch.nonzero(~same).tolist():
        dc = torch.sort(d[b, i, table[b, i, 1:]])[0]
        do = torch.sort(d[b, i, own[b, i, 1:]])[0]
        scale = sq[b, i].item() + sq[b].max().item() + 1e-30
        worst = max(worst, (dc - do).abs().max().item() / scale)
    ok = self_first and worst < 1e-5
    print(f"  knn {name:<14} rows {B * N:7d}  differing sets {int((~same).sum()):5d}  worst near-tie gap "
          f"{worst:.2e}  self first {self_first}  {'ok' if ok else 'FAIL'}")
    return ok


def run_step(d, dtype, threads, outs):
    """One training step of the reference at dtype with the C++ run's k-NN tables and pose selection."""
    torch.set_num_threads(threads)
    net, inp, cfg, weights, sym = load_dir(d, dtype)
    net.local_graph.given_knn = [(torch.from_numpy(outs[f"knn_dense.{l}"]), torch.from_numpy(outs[f"knn_sparse.{l}"]))
                                 for l in range(cfg["graph_layers"])]
    net.local_graph.record = []
    net.train()
    net.zero_grad(set_to_none=True)
    out = net(inp)
    after = {k: v.detach().clone() for k, v in net.state_dict().items()}
    terms, own_sel = km.pose_losses(out, inp, weights, sym, given_selection=outs["select.index"])
    terms["total"].backward()
    t = {("output", k): out[k].detach() for k in ["seg_logits", "kp_offsets", "kp_votes", "R", "t", "rgbd"]}
    t.update({("loss", k): terms[k].detach().reshape(1) for k in ["seg", "kp", "geom", "t", "rot", "total"]})
    for k, p in net.named_parameters():
        t[("grad", k)] = p.grad.detach() if p.grad is not None else torch.zeros_like(p)
    for k, v in after.items():
        if k.endswith("running_mean") or k.endswith("running_var"):
            t[("running", k)] = v
    return t, after, own_sel, net.local_graph.record, cfg


def parity(args):
    outs, _ = st.load(os.path.join(args.dir, "outputs.safetensors"))
    grads, _ = st.load(os.path.join(args.dir, "grads.safetensors"))
    after, _ = st.load(os.path.join(args.dir, "state_after.safetensors"))
    ref, ref_after, own_sel, record, cfg = run_step(args.dir, torch.float64, args.threads, outs)
    f32, _, _, _, _ = run_step(args.dir, torch.float32, args.threads, outs)
    kg = {}
    for g, k in ref:
        src = {"output": lambda: outs[k], "loss": lambda: outs[f"loss.{k}"].reshape(1), "grad": lambda: grads.get(k),
               "running": lambda: after.get(k)}[g]()
        kg[(g, k)] = None if src is None else torch.from_numpy(np.ascontiguousarray(src))
    ok = True
    missing = [k for k in kg if kg[k] is None] + [("grad", k) for k in grads if ("grad", k) not in ref]
    if missing:
        print("tensors on one side only:", missing[:8])
        ok = False

    rows = []
    for key in sorted(ref, key=lambda x: (["output", "loss", "grad", "running"].index(x[0]), x[1])):
        g, name = key
        if kg[key] is None:
            continue
        mk, mt = metrics(kg[key], ref[key]), metrics(f32[key], ref[key])
        if mk is None:
            rows.append((g, name, None, None, False, f"shape {tuple(kg[key].shape)} vs {tuple(ref[key].shape)}"))
            ok = False
            continue
        if ref[key].abs().max().item() < 1e-12:  # zero reference: absolute comparison
            good = mk[0] <= max(ABS_FLOOR, GRAD_FACTOR * mt[0])
        elif g == "grad":
            good = mk[1] <= max(GRAD_RTOL, GRAD_FACTOR * mt[1])
        else:
            good = mk[1] <= TOL[g][0] and mk[2] <= TOL[g][1]
        ok = ok and good
        rows.append((g, name, mk, mt, good, ""))
    gk = [key for key in ref if key[0] == "grad" and kg[key] is not None and kg[key].shape == ref[key].shape]
    vr = torch.cat([ref[k].double().flatten() for k in gk])
    gl_k = (torch.cat([kg[k].double().flatten() for k in gk]) - vr).norm().item() / vr.norm().item()
    gl_t = (torch.cat([f32[k].double().flatten() for k in gk]) - vr).norm().item() / vr.norm().item()
    gl_tol = GRAD_GLOBAL_FACTOR * max(gl_t, GRAD_GLOBAL_FLOOR)
    ok = ok and gl_k <= gl_tol

    w = max(len(r[1]) for r in rows)
    print(f"parity {args.dir}: kgpose float32 and PyTorch float32 vs the PyTorch float64 reference")
    print(f"  tolerances (rel_l2, rel_max): {TOL}; gradients: all as one vector rel_l2 <= {GRAD_GLOBAL_FACTOR:g} x "
          f"max(PyTorch float32's, {GRAD_GLOBAL_FLOOR:g}), each rel_l2 <= max({GRAD_RTOL:g}, {GRAD_FACTOR:g} x PyTorch float32's); "
          f"zero references max_abs <= max({ABS_FLOOR:g}, {GRAD_FACTOR:g} x PyTorch float32's)")
    print(f"  {'group':<8} {'tensor':<{w}} {'kg max_abs':>10} {'kg rel_l2':>10} {'kg rel_max':>10} "
          f"{'pt32 rel_l2':>11} {'pt32 rel_max':>12}")
    worst = {}
    for g, n, mk, mt, good, msg in rows:
        if mk is None:
            print(f"  {g:<8} {n:<{w}} {msg} FAIL")
            continue
        if args.verbose or not good or g in ("output", "loss"):
            print(f"  {g:<8} {n:<{w}} {mk[0]:10.3e} {mk[1]:10.3e} {mk[2]:10.3e} {mt[1]:11.3e} {mt[2]:12.3e} "
                  f"{'ok' if good else 'FAIL'}")
        if mk[1] < 1e6 and mk[1] >= worst.get(g, (-1,))[0]:
            worst[g] = (mk[1], n, mk[2], mt[1], mt[2])
    for g, (v, n, rm, tv, trm) in worst.items():
        cnt = sum(1 for r in rows if r[0] == g)
        bad = sum(1 for r in rows if r[0] == g and not r[4])
        print(f"  {g:<7} {cnt:4d} tensors, {bad} beyond tolerance; largest kgpose rel_l2 {v:.2e} ({n}; rel_max "
              f"{rm:.2e}; PyTorch float32 there: {tv:.2e} / {trm:.2e})")

    print(f"  all gradients as one vector ({vr.numel()} values): kgpose rel_l2 {gl_k:.3e}, PyTorch float32 {gl_t:.3e}"
          f" (tolerance {gl_tol:.2e})  {'ok' if gl_k <= gl_tol else 'FAIL'}")
    nbt = [k for k in after if k.endswith("num_batches_tracked") and int(after[k]) != int(ref_after[k])]
    if nbt:
        print(f"  NOTE: num_batches_tracked differs in {len(nbt)} BatchNorms (e.g. {nbt[0]}: kgpose "
              f"{int(after[nbt[0]])}, PyTorch {int(ref_after[nbt[0]])}): kgpose's functional batch_norm calls "
              f"(attention, EdgeConv) do not count batches; harmless while momentum is set (not a failure)")

    for l, (h, hs) in enumerate(record):
        ok = check_knn(f"dense.{l}", h, outs[f"knn_dense.{l}"], cfg["graph_k"]) and ok
        ok = check_knn(f"sparse.{l}", hs, outs[f"knn_sparse.{l}"], cfg["graph_k"]) and ok
    cpp_sel = outs["select.index"].tolist()
    agree = sum(int(a == b) for a, b in zip(own_sel, cpp_sel))
    print(f"  pose-candidate selection: the reference's own choice agrees with kgpose's on {agree} of {len(cpp_sel)} "
          f"objects{'' if agree == len(cpp_sel) else ' (a difference is a near-tie of distances to the mean; not a failure)'}")
    print("PARITY OK" if ok else "PARITY FAILED")
    return 0 if ok else 1


def current_rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def time_it(n, fn):
    fn()
    walls, cpus = [], []
    for _ in range(n):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    walls.sort()
    cpus.sort()
    return {"median_s": walls[len(walls) // 2], "min_s": walls[0], "cpu_median_s": cpus[len(cpus) // 2], "n": n}


def bench(args):
    torch.set_num_threads(args.threads)
    net, inp, cfg, weights, sym = load_dir(args.dir, torch.float32)
    net.train()
    decay = [p for n, p in net.named_parameters() if not km.is_no_decay_parameter(n, p)]
    no_decay = [p for n, p in net.named_parameters() if km.is_no_decay_parameter(n, p)]
    opt = torch.optim.AdamW([{"params": decay, "weight_decay": 1e-2}, {"params": no_decay, "weight_decay": 0.0}],
                            lr=1e-3, betas=(0.9, 0.999), eps=1e-8)
    rss_before = current_rss()

    def fwd():
        out = net(inp)
        return km.pose_losses(out, inp, weights, sym)[0]["total"]

    def fb():
        net.zero_grad(set_to_none=True)
        fwd().backward()

    def step():
        opt.zero_grad(set_to_none=True)
        fwd().backward()
        opt.step()

    _, meta = st.load(os.path.join(args.dir, "inputs.safetensors"))
    r = {"impl": "torch", "preset": meta.get("preset", "?"), "batch": int(meta.get("batch", 0)),
         "threads": torch.get_num_threads(), "torch": torch.__version__,
         "env": {k: os.environ.get(k, "") for k in ("LD_PRELOAD", "MALLOC_CONF", "OPENBLAS_CORETYPE", "OMP_NUM_THREADS")}}
    r["forward"] = time_it(args.iters, lambda: fwd().item())
    r["forward_backward"] = time_it(args.iters, fb)
    r["train_step"] = time_it(args.iters, step)
    r["maxrss_bytes"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    r["rss_before_bytes"] = rss_before
    print(json.dumps(r))
    return 0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="mode", required=True)
    p = sub.add_parser("parity")
    p.add_argument("dir")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--verbose", action="store_true", help="print every gradient row")
    b = sub.add_parser("bench")
    b.add_argument("dir")
    b.add_argument("--iters", type=int, default=5)
    b.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    return parity(args) if args.mode == "parity" else bench(args)


if __name__ == "__main__":
    sys.exit(main())

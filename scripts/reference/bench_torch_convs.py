#!/usr/bin/python3
"""PyTorch reference timings for the kernel and branch benchmarks (issues 2 and 3), on this machine.

  bench_torch_convs.py [--threads 2] [--what convs,rgb,randla] [--min-seconds 1]

convs: conv2d at the shapes of kg_bench_conv (forward without autograd, and forward + backward to the input,
weight and bias), GFLOP/s counted as kg_bench_conv counts them (2 x MACs, x3 for forward + backward), best and
median of the repetitions. rgb: the FFB6D RGB branch of scripts/reference/kgpose_torch_model.py (width 1, batch
1, train mode, dropout 0) at 120x160 and 480x640: forward without autograd, and forward + backward of the
full-resolution output's sum, min and median milliseconds (kg_bench_nn's bm_rgb measures the same passes).
randla: the RandLA-Net encoder-decoder (FFB6D's YCB config) at 2,048 and 12,800 points on random neighbour
tables, as kg_bench_nn's bm_randla.

Run with Debian's /usr/bin/python3 (python3-torch). PyTorch's CPU tuning guides use jemalloc; to time it that
way, as scripts/bench_vs_torch.sh does:
  LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libjemalloc.so.2 \\
  MALLOC_CONF=oversize_threshold:1,background_thread:true,metadata_thp:auto,dirty_decay_ms:-1,muzzy_decay_ms:-1 \\
  OMP_NUM_THREADS=2 /usr/bin/python3 scripts/reference/bench_torch_convs.py
"""
import argparse
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import kgpose_torch_model as km  # noqa: E402

# name, C, H, W, O, K, stride, pad, dilation (the shapes of tests/bench/bench_conv.cpp)
CONVS = [
    ("target_64x240x320_3x3", 64, 240, 320, 64, 3, 1, 1, 1),
    ("conv1_3x480x640_7x7s2", 3, 480, 640, 64, 7, 2, 3, 1),
    ("layer1_64x120x160_3x3", 64, 120, 160, 64, 3, 1, 1, 1),
    ("layer2_128x60x80_3x3", 128, 60, 80, 128, 3, 1, 1, 1),
    ("layer3_256x60x80_3x3d2", 256, 60, 80, 256, 3, 1, 2, 2),
    ("layer4_512x60x80_3x3d4", 512, 60, 80, 512, 3, 1, 4, 4),
    ("small_layer1_64x30x40_3x3", 64, 30, 40, 64, 3, 1, 1, 1),
    ("small_layer3_256x15x20_3x3", 256, 15, 20, 256, 3, 1, 1, 1),
    ("small_layer4_512x15x20_3x3", 512, 15, 20, 512, 3, 1, 1, 1),
    ("small_up1_1024x30x40_3x3", 1024, 30, 40, 256, 3, 1, 1, 1),
    ("small_up3_64x120x160_3x3", 64, 120, 160, 64, 3, 1, 1, 1),
]


def timed(fn, min_seconds, min_reps=3):
    for _ in range(2):
        fn()
    ts, start = [], time.perf_counter()
    while len(ts) < min_reps or time.perf_counter() - start < min_seconds:
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    ts.sort()
    return ts[0], ts[len(ts) // 2]


def bench_convs(min_seconds):
    for name, C, H, W, O, K, s, p, d in CONVS:
        x = torch.randn(1, C, H, W, requires_grad=True)
        conv = torch.nn.Conv2d(C, O, K, s, p, d)
        with torch.no_grad():
            OH, OW = conv(x).shape[2:]
        flops = 2.0 * C * O * K * K * OH * OW

        def fwd():
            with torch.no_grad():
                conv(x)

        def fwdbwd():
            y = conv(x)
            y.backward(torch.ones_like(y))

        for label, fn, mult in (("fwd", fwd, 1), ("fwdbwd", fwdbwd, 3)):
            best, med = timed(fn, min_seconds)
            print(f"{name}_{label}: best {flops * mult / best / 1e9:.0f} GFLOP/s ({best * 1e3:.2f} ms), "
                  f"median {flops * mult / med / 1e9:.0f} GFLOP/s", flush=True)


def bench_rgb(min_seconds):
    torch.manual_seed(0)
    net = km.RgbBranch(1.0, 0.0, 0.0).train()

    def run(x):
        f = net.pre(x)
        for i in range(4):
            f = net.ds_stage(i, f)
        f = net.up_stage(1, net.up_stage(0, f))  # up_1, up_2
        net.up_stage(2, f)  # final at half resolution (computed as kgpose's RgbBranch does; no gradient)
        return net.up_stage(3, f)  # final(up_3)

    for H, W in ((120, 160), (480, 640)):
        x = torch.randn(1, 3, H, W)

        def fwd():
            with torch.no_grad():
                run(x)

        def fwdbwd():
            run(x).sum().backward()

        for label, fn in (("fwd", fwd), ("fwdbwd", fwdbwd)):
            best, med = timed(fn, min_seconds)
            print(f"rgb_{H}x{W}_{label}: min {best * 1e3:.1f} ms, median {med * 1e3:.1f} ms", flush=True)


def bench_randla(min_seconds):
    """RandLA-Net encoder-decoder (FFB6D's YCB config), batch 1, random tables as kg_bench_nn's bm_randla."""
    torch.manual_seed(0)
    rc = {"in_c": 9, "d_out": [32, 64, 128, 256], "bn_eps": 1e-6, "bn_momentum": 0.99}
    net = km.RandlaNet(rc).train()
    k, L = 16, 4
    for N in (2048, 12800):
        feats = torch.randn(1, 9, N)
        xyz, neigh, sub, interp, n = [], [], [], [], N
        for i in range(L):
            m = n // 4
            xyz.append(torch.rand(1, n, 3))
            nb = torch.randint(0, n, (1, n, k))
            neigh.append(nb)
            sub.append(nb[:, :m].contiguous())
            interp.append(torch.randint(0, m, (1, n, 1)))
            n = m

        def run():
            f = net.fc0(feats)
            enc, sampled = [], []
            for i in range(L):
                enc.append(net.dilated_res_blocks[i](f, xyz[i], neigh[i]))
                sampled.append(km.random_sample(enc[-1], sub[i]))
                f = sampled[-1]
            for j in range(L):
                skip = sampled[L - j - 2] if j < L - 1 else enc[0]
                f = net.up_stage(j, skip, f, interp[L - j - 1])
            return f

        def fwd():
            with torch.no_grad():
                run()

        def fwdbwd():
            run().sum().backward()

        for label, fn in (("fwd", fwd), ("fwdbwd", fwdbwd)):
            best, med = timed(fn, min_seconds)
            print(f"randla_{N}_{label}: min {best * 1e3:.1f} ms, median {med * 1e3:.1f} ms", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--what", default="convs,rgb,randla", help="comma list of convs, rgb, randla")
    ap.add_argument("--min-seconds", type=float, default=1.0, help="per measurement")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, "
          f"LD_PRELOAD={os.environ.get('LD_PRELOAD', '')}", flush=True)
    what = set(a.what.split(","))
    if "convs" in what:
        bench_convs(a.min_seconds)
    if "rgb" in what:
        bench_rgb(a.min_seconds)
    if "randla" in what:
        bench_randla(a.min_seconds)


if __name__ == "__main__":
    main()

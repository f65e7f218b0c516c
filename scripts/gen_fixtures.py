#!/usr/bin/python3
"""Writes tests/fixtures/torch_ops.safetensors: PyTorch reference values for tests/core/test_torch_parity.cpp.

Run with Debian's interpreter, which has python3-torch:  /usr/bin/python3 scripts/gen_fixtures.py
CI never runs this; the output file is committed. For every case "<name>" the file holds the inputs
("<name>.x", ".w", ...), the op's parameters as an i64 tensor ("<name>.params", layout documented per op
below and in the C++ test), the output ("<name>.y"), a fixed random upstream gradient ("<name>.gy") and the
input gradients of y.backward(gy) ("<name>.gx", ".gw", ".gb"). All float tensors are float32.
The safetensors format is written directly (8-byte little-endian header length, JSON header, raw data).
"""
import json
import os
import struct
import sys

import torch
import torch.nn.functional as F

SEED = 0
OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "fixtures", "torch_ops.safetensors")

tensors = {}


def put(name, t):
    tensors[name] = t.detach().contiguous().cpu()


def params(name, values):
    put(name + ".params", torch.tensor(values, dtype=torch.int64))


def leaf(*shape, mean=0.0, std=1.0):
    return (torch.randn(*shape) * std + mean).requires_grad_(True)


def finish(name, y, inputs):
    """Stores y, a random upstream gradient and the gradients of the named inputs."""
    gy = torch.randn_like(y)
    y.backward(gy)
    put(name + ".y", y)
    put(name + ".gy", gy)
    for key, t in inputs.items():
        put(name + "." + key, t)
        if t.grad is not None:
            put(name + ".g" + key, t.grad)


def conv_cases():
    # params: stride_h, stride_w, pad_h, pad_w, dil_h, dil_w
    cases = {
        "conv2d_3x3": ((2, 3, 9, 8), (4, 3, 3, 3), (1, 1, 1, 1, 1, 1)),
        "conv2d_strided": ((1, 4, 11, 10), (5, 4, 3, 2), (2, 1, 1, 0, 1, 2)),
        "conv2d_7x7s2": ((2, 3, 13, 12), (6, 3, 7, 7), (2, 2, 3, 3, 1, 1)),
        "conv2d_dilated": ((1, 5, 10, 9), (3, 5, 3, 3), (1, 1, 2, 2, 2, 2)),
        "conv2d_1x1s2": ((2, 6, 7, 8), (4, 6, 1, 1), (2, 2, 0, 0, 1, 1)),
    }
    for name, (xs, ws, p) in cases.items():
        x, w, b = leaf(*xs), leaf(*ws, std=0.3), leaf(ws[0])
        y = F.conv2d(x, w, b, stride=(p[0], p[1]), padding=(p[2], p[3]), dilation=(p[4], p[5]))
        params(name, list(p))
        finish(name, y, {"x": x, "w": w, "b": b})


def bn_cases():
    # params: training (0/1); momentum 0.1, eps 1e-5. Running stats before: ".rm0", ".rv0"; after: ".rm", ".rv".
    shapes = {"bn_train_4d": (4, 3, 5, 6), "bn_train_3d": (4, 5, 7), "bn_train_2d": (8, 5), "bn_eval_4d": (2, 3, 4, 5)}
    for name, shape in shapes.items():
        training = "train" in name
        c = shape[1]
        x = leaf(*shape, mean=2.0, std=3.0)
        w, b = leaf(c), leaf(c)
        rm0, rv0 = torch.randn(c), torch.rand(c) + 0.5
        rm, rv = rm0.clone(), rv0.clone()
        y = F.batch_norm(x, rm, rv, w, b, training=training, momentum=0.1, eps=1e-5)
        params(name, [1 if training else 0])
        put(name + ".rm0", rm0)
        put(name + ".rv0", rv0)
        put(name + ".rm", rm)
        put(name + ".rv", rv)
        finish(name, y, {"x": x, "w": w, "b": b})


def pool_cases():
    # params: kernel_h, kernel_w, stride_h, stride_w, pad_h, pad_w, ceil_mode, count_include_pad
    maxp = {
        "maxpool_k3s2p1": ((2, 3, 9, 10), (3, 3, 2, 2, 1, 1, 0, 1)),
        "maxpool_k2ceil": ((1, 2, 7, 7), (2, 2, 2, 2, 0, 0, 1, 1)),
    }
    for name, (xs, p) in maxp.items():
        x = leaf(*xs)
        y = F.max_pool2d(x, (p[0], p[1]), (p[2], p[3]), (p[4], p[5]), ceil_mode=bool(p[6]))
        params(name, list(p))
        finish(name, y, {"x": x})
    avgp = {
        "avgpool_k3s2p1": ((2, 3, 9, 10), (3, 3, 2, 2, 1, 1, 0, 1)),
        "avgpool_ceil_nopad": ((1, 2, 8, 7), (3, 2, 2, 2, 1, 1, 1, 0)),
        "avgpool_ceil_pad": ((1, 2, 8, 7), (3, 3, 2, 2, 1, 1, 1, 1)),
    }
    for name, (xs, p) in avgp.items():
        x = leaf(*xs)
        y = F.avg_pool2d(x, (p[0], p[1]), (p[2], p[3]), (p[4], p[5]), ceil_mode=bool(p[6]),
                         count_include_pad=bool(p[7]))
        params(name, list(p))
        finish(name, y, {"x": x})
    # params: out_h, out_w (the PSP bins 1, 2, 3, 6 and a non-square one)
    for oh, ow in ((1, 1), (2, 2), (3, 3), (6, 6), (4, 5)):
        name = "adaptive_%dx%d" % (oh, ow)
        x = leaf(2, 3, 13, 11)
        y = F.adaptive_avg_pool2d(x, (oh, ow))
        params(name, [oh, ow])
        finish(name, y, {"x": x})


def resample_cases():
    # params: out_h, out_w, align_corners
    for oh, ow in ((9, 12), (3, 4), (10, 14)):
        for ac in (0, 1):
            name = "bilinear_%dx%d_ac%d" % (oh, ow, ac)
            x = leaf(2, 3, 5, 7)
            y = F.interpolate(x, size=(oh, ow), mode="bilinear", align_corners=bool(ac))
            params(name, [oh, ow, ac])
            finish(name, y, {"x": x})
    # params: out_h, out_w
    for oh, ow in ((9, 12), (3, 4), (10, 14), (17, 6)):
        name = "nearest_%dx%d" % (oh, ow)
        x = leaf(2, 2, 5, 7)
        y = F.interpolate(x, size=(oh, ow), mode="nearest")
        params(name, [oh, ow])
        finish(name, y, {"x": x})


def softmax_gather_cases():
    # params: dim
    for dim in (1, -1):
        for fn, tag in ((F.softmax, "softmax"), (F.log_softmax, "log_softmax")):
            name = "%s_dim%d" % (tag, dim) if dim >= 0 else "%s_dimm1" % tag
            x = leaf(3, 4, 5, std=2.0)
            y = fn(x, dim=dim)
            params(name, [dim])
            finish(name, y, {"x": x})
    # params: dim; ".index" is i64. Repeated indices make the backward a scatter-add.
    for dim, ishape in ((1, (2, 6, 5)), (2, (2, 4, 3))):
        name = "gather_dim%d" % dim
        x = leaf(2, 4, 5)
        index = torch.randint(0, x.shape[dim], ishape, dtype=torch.int64)
        y = torch.gather(x, dim, index)
        params(name, [dim])
        put(name + ".index", index)
        finish(name, y, {"x": x})


def linalg_norm_cases():
    # matmul with broadcast batch dims and a 1-D operand; params: unused (0)
    a, b = leaf(2, 1, 4, 5), leaf(3, 5, 6)
    params("matmul_broadcast", [0])
    finish("matmul_broadcast", torch.matmul(a, b), {"a": a, "b": b})
    a, b = leaf(3, 4, 5), leaf(5)
    params("matmul_vector", [0])
    finish("matmul_vector", torch.matmul(a, b), {"a": a, "b": b})
    x, w, bias = leaf(2, 5, 6), leaf(3, 6), leaf(3)
    params("linear_3d", [0])
    finish("linear_3d", F.linear(x, w, bias), {"x": x, "w": w, "b": bias})
    # pointwise conv1d (kernel size 1); params: unused (0)
    x, w, bias = leaf(2, 6, 9), leaf(4, 6, 1), leaf(4)
    params("conv1d_1x1", [0])
    finish("conv1d_1x1", F.conv1d(x, w, bias), {"x": x, "w": w, "b": bias})
    # layer_norm over the last k dims; params: k
    for k in (1, 2):
        name = "layernorm_last%d" % k
        x = leaf(3, 4, 5, mean=1.0, std=2.0)
        w, bias = leaf(*x.shape[3 - k:]), leaf(*x.shape[3 - k:])
        params(name, [k])
        finish(name, F.layer_norm(x, x.shape[3 - k:], w, bias, eps=1e-5), {"x": x, "w": w, "b": bias})


def write_safetensors(path, named, metadata):
    dtypes = {torch.float32: "F32", torch.float64: "F64", torch.int64: "I64", torch.int32: "I32"}
    header, blobs, offset = {"__metadata__": metadata}, [], 0
    for name in sorted(named):
        t = named[name]
        data = t.numpy().tobytes()  # little-endian on x86-64
        header[name] = {"dtype": dtypes[t.dtype], "shape": list(t.shape), "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    text = json.dumps(header, separators=(",", ":")).encode("utf-8")
    text += b" " * ((8 - len(text) % 8) % 8)  # align the data section to 8 bytes
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(struct.pack("<Q", len(text)))
        f.write(text)
        for b in blobs:
            f.write(b)
    os.replace(tmp, path)


def main():
    torch.manual_seed(SEED)
    torch.set_num_threads(1)
    conv_cases()
    bn_cases()
    pool_cases()
    resample_cases()
    softmax_gather_cases()
    linalg_norm_cases()
    meta = {"generator": "scripts/gen_fixtures.py", "seed": str(SEED), "torch_version": torch.__version__}
    write_safetensors(os.path.normpath(OUT), tensors, meta)
    print("wrote %d tensors to %s" % (len(tensors), os.path.normpath(OUT)), file=sys.stderr)


if __name__ == "__main__":
    main()

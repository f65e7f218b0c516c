#!/usr/bin/python3
"""Convert a torchvision ResNet34 checkpoint (.pth) into kgpose's safetensors weights for the RGB backbone.

Usage: /usr/bin/python3 scripts/convert_torchvision_resnet34.py resnet34-333f7ec4.pth out.safetensors [--prefix P]

The keys stay torchvision's ("conv1.weight", "layer1.0.conv1.weight", "layer2.0.downsample.0.weight",
"bn1.running_mean", ...), which are also kgpose's ResNet34 names (nn/kgpose/resnet34.h); the classifier
(fc.*) is dropped because FFB6D never uses it. BatchNorm's num_batches_tracked is added (0) when the
checkpoint predates it. kgpose's RgbBranch loads the result with load_backbone() (keys without prefix);
--prefix feats. gives the keys of the whole RGB branch instead. Every key is checked against the ResNet34
layout ([3, 4, 6, 3] BasicBlocks), so a ResNet18/50 checkpoint is refused with the offending keys.
Needs Debian's python3-torch only (the safetensors format is written here, no safetensors package).
"""
import argparse
import collections
import json
import os
import struct
import sys
import tempfile

BLOCKS = (3, 4, 6, 3)
BN_KEYS = ("weight", "bias", "running_mean", "running_var", "num_batches_tracked")


def expected_keys():
    keys = ["conv1.weight"] + ["bn1." + k for k in BN_KEYS]
    inplanes = 64
    for li, n in enumerate(BLOCKS):
        planes = 64 << li
        for b in range(n):
            p = "layer%d.%d." % (li + 1, b)
            keys += [p + "conv1.weight"] + [p + "bn1." + k for k in BN_KEYS]
            keys += [p + "conv2.weight"] + [p + "bn2." + k for k in BN_KEYS]
            if b == 0 and (li > 0 or inplanes != planes):
                keys += [p + "downsample.0.weight"] + [p + "downsample.1." + k for k in BN_KEYS]
        inplanes = planes
    return keys


def convert(state_dict):
    """torchvision ResNet34 state_dict -> OrderedDict with kgpose's names (float32 / int64, contiguous)."""
    import torch
    sd = collections.OrderedDict((k[len("module."):] if k.startswith("module.") else k, v)
                                 for k, v in state_dict.items())
    want = expected_keys()
    out = collections.OrderedDict()
    missing = []
    for k in want:
        if k in sd:
            v = sd[k]
            out[k] = v.detach().to(torch.int64 if k.endswith("num_batches_tracked") else torch.float32).contiguous()
        elif k.endswith("num_batches_tracked"):
            out[k] = torch.zeros((), dtype=torch.int64)
        else:
            missing.append(k)
    unexpected = [k for k in sd if k not in out and not k.startswith("fc.")]
    if missing or unexpected:
        raise SystemExit("not a torchvision ResNet34 state_dict:\n  missing: %s\n  unexpected: %s"
                         % (", ".join(missing) or "-", ", ".join(unexpected) or "-"))
    return out


_DTYPES = {"torch.float32": "F32", "torch.float64": "F64", "torch.int64": "I64", "torch.int32": "I32",
           "torch.uint8": "U8", "torch.bool": "BOOL"}


def save_safetensors(path, tensors, metadata=None):
    """Writes {name: torch.Tensor} in the safetensors layout, atomically (temp file + rename)."""
    header, blobs, offset = {}, [], 0
    for name, t in tensors.items():
        t = t.detach().contiguous().cpu()
        data = t.numpy().tobytes() if t.numel() else b""
        header[name] = {"dtype": _DTYPES[str(t.dtype)], "shape": list(t.shape),
                        "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    if metadata:
        header["__metadata__"] = {str(k): str(v) for k, v in metadata.items()}
    hjson = json.dumps(header, separators=(",", ":")).encode()
    hjson += b" " * ((8 - len(hjson) % 8) % 8)
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp_", suffix=".safetensors")
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; a weights file is as readable as any other
        with os.fdopen(fd, "wb") as f:
            f.write(struct.pack("<Q", len(hjson)))
            f.write(hjson)
            for b in blobs:
                f.write(b)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("pth")
    ap.add_argument("out")
    ap.add_argument("--prefix", default="", help='prepended to every key, e.g. "feats."')
    a = ap.parse_args(argv)
    import torch
    sd = torch.load(a.pth, map_location="cpu")
    for k in ("state_dict", "model"):
        if isinstance(sd, dict) and k in sd and isinstance(sd[k], dict):
            sd = sd[k]
    if not isinstance(sd, dict):
        sd = sd.state_dict()
    conv = convert(sd)
    save_safetensors(a.out, collections.OrderedDict((a.prefix + k, v) for k, v in conv.items()),
                     {"format": "kgpose-weights", "source": os.path.basename(a.pth),
                      "converter": "scripts/convert_torchvision_resnet34.py"})
    n_param = sum(v.numel() for k, v in conv.items() if k.endswith(("weight", "bias")))
    print("wrote %d tensors (%d parameters) to %s" % (len(conv), n_param, a.out))


if __name__ == "__main__":
    main(sys.argv[1:])

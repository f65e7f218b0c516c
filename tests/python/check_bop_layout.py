"""Reads a BOP-format root as BOP specifies it (bop_toolkit's docs/bop_datasets_format.md), with nothing but
json, PIL and numpy: the check that kgpose_synth --format bop writes files another reader understands.

    python3 check_bop_layout.py BOP_ROOT

Exits 1 naming the first file that does not follow the format.
"""
import json
import os
import sys

import numpy as np
from PIL import Image


def fail(msg):
    print("check_bop_layout: " + msg, file=sys.stderr)
    sys.exit(1)


def load(path):
    with open(path) as f:
        return json.load(f)


def int_keys(d, path):
    out = {}
    for k, v in d.items():
        if not k.isdigit():
            fail(f"{path}: key {k!r} is not an integer id")
        out[int(k)] = v
    return out


def rotation(values, where):
    R = np.array(values, dtype=np.float64).reshape(3, 3)
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        fail(f"{where}: not a rotation matrix")
    return R


def read_ply_vertices(path):
    with open(path, "rb") as f:
        header = []
        while True:
            line = f.readline().decode("ascii").strip()
            header.append(line)
            if line == "end_header":
                break
        if header[0] != "ply" or not header[1].startswith("format ascii"):
            fail(f"{path}: expected an ASCII PLY")
        n = next(int(h.split()[2]) for h in header if h.startswith("element vertex"))
        props = [h.split()[2] for h in header if h.startswith("property float")]
        if props[:3] != ["x", "y", "z"]:
            fail(f"{path}: the first vertex properties are {props[:3]}, expected x y z")
        rows = [f.readline().split() for _ in range(n)]
    return np.array([[float(v) for v in r[:3]] for r in rows])


def bbox(mask):
    ys, xs = np.nonzero(mask)
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min()), int(ys.max() - ys.min())]


def main(root):
    models = int_keys(load(os.path.join(root, "models", "models_info.json")), "models_info.json")
    for obj, info in models.items():
        where = f"models_info.json object {obj}"
        for k in ("diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z"):
            if not isinstance(info.get(k), (int, float)):
                fail(f"{where}: no number {k}")
        for s in info.get("symmetries_discrete", []):
            T = np.array(s, dtype=np.float64).reshape(4, 4)
            rotation(T[:3, :3].ravel(), where + " symmetry")
            if not np.allclose(T[3], [0, 0, 0, 1]):
                fail(f"{where}: a discrete symmetry's last row is not 0 0 0 1")
        for s in info.get("symmetries_continuous", []):
            if len(s["axis"]) != 3 or len(s["offset"]) != 3 or np.linalg.norm(s["axis"]) == 0:
                fail(f"{where}: a continuous symmetry needs a 3-vector axis and offset")
        v = read_ply_vertices(os.path.join(root, "models", f"obj_{obj:06d}.ply"))
        lo = np.array([info["min_x"], info["min_y"], info["min_z"]])
        size = np.array([info["size_x"], info["size_y"], info["size_z"]])
        if np.abs(v.min(0) - lo).max() > 0.01 or np.abs(v.max(0) - lo - size).max() > 0.01:
            fail(f"models/obj_{obj:06d}.ply: its vertices' box differs from models_info.json's (mm)")
        if not (np.linalg.norm(size) * 0.5 <= info["diameter"] <= np.linalg.norm(size) + 0.01):
            fail(f"{where}: diameter {info['diameter']} does not fit the box {size}")
    cam = load(os.path.join(root, "camera.json"))
    W, H = cam["width"], cam["height"]

    images = 0
    gt_of = {}
    for split in ("train_pbr", "val", "test"):
        sdir = os.path.join(root, split)
        if not os.path.isdir(sdir):
            continue
        for scene in sorted(os.listdir(sdir)):
            d = os.path.join(sdir, scene)
            gt = int_keys(load(os.path.join(d, "scene_gt.json")), d + "/scene_gt.json")
            info = int_keys(load(os.path.join(d, "scene_gt_info.json")), d + "/scene_gt_info.json")
            camera = int_keys(load(os.path.join(d, "scene_camera.json")), d + "/scene_camera.json")
            if set(gt) != set(info) or set(gt) != set(camera):
                fail(f"{d}: scene_gt, scene_gt_info and scene_camera list different images")
            for im, insts in gt.items():
                where = f"{d} image {im}"
                K = np.array(camera[im]["cam_K"], dtype=np.float64).reshape(3, 3)
                if not np.isclose(K[0, 0], cam["fx"]) or not np.isclose(K[1, 2], cam["cy"]):
                    fail(f"{where}: cam_K differs from camera.json")
                rgb = Image.open(os.path.join(d, "rgb", f"{im:06d}.png"))
                depth = np.array(Image.open(os.path.join(d, "depth", f"{im:06d}.png")))
                if rgb.mode != "RGB" or rgb.size != (W, H) or depth.shape != (H, W):
                    fail(f"{where}: rgb is {rgb.mode} {rgb.size}, depth {depth.shape}; expected RGB {W}x{H}")
                depth_mm = depth.astype(np.float64) * camera[im]["depth_scale"]
                if len(insts) != len(info[im]):
                    fail(f"{where}: scene_gt and scene_gt_info have different instance counts")
                for g, (inst, gi) in enumerate(zip(insts, info[im])):
                    w = f"{where} instance {g}"
                    rotation(inst["cam_R_m2c"], w)
                    t = np.array(inst["cam_t_m2c"], dtype=np.float64)
                    name = f"{im:06d}_{g:06d}.png"
                    visib = np.array(Image.open(os.path.join(d, "mask_visib", name)))
                    whole = np.array(Image.open(os.path.join(d, "mask", name)))
                    if not set(np.unique(visib)) <= {0, 255} or not set(np.unique(whole)) <= {0, 255}:
                        fail(f"{w}: masks must hold 0 and 255 only")
                    if np.any(visib & ~whole):
                        fail(f"{w}: the visible mask is not inside the whole mask")
                    if int((visib > 0).sum()) != gi["px_count_visib"]:
                        fail(f"{w}: px_count_visib {gi['px_count_visib']} != mask_visib's {(visib > 0).sum()}")
                    if gi["px_count_all"] < int((whole > 0).sum()) or not 0 <= gi["visib_fract"] <= 1:
                        fail(f"{w}: px_count_all / visib_fract inconsistent with the masks")
                    if gi["px_count_visib"] > 0:
                        if bbox(visib > 0) != gi["bbox_visib"]:
                            fail(f"{w}: bbox_visib {gi['bbox_visib']} != the mask's {bbox(visib > 0)}")
                        z = depth_mm[(visib > 0) & (depth > 0)]
                        r = models[inst["obj_id"]]["diameter"]
                        if z.size and not (t[2] - r <= np.median(z) <= t[2] + r):
                            fail(f"{w}: the visible depth ({np.median(z):.0f} mm) is not near t_z = {t[2]:.0f} mm")
                    if inst["obj_id"] not in models:
                        fail(f"{w}: obj_id {inst['obj_id']} is not in models_info.json")
                if split == "test":
                    gt_of[(int(scene), im)] = [i["obj_id"] for i in insts]
                images += 1
    targets = load(os.path.join(root, "test_targets_bop19.json"))
    for t in targets:
        objs = gt_of.get((t["scene_id"], t["im_id"]))
        if objs is None or objs.count(t["obj_id"]) != t["inst_count"]:
            fail(f"test_targets_bop19.json: target {t} does not match test/ scene_gt.json")
    if images == 0 or not targets:
        fail("no image or no test target")
    print(f"check_bop_layout: {len(models)} models, {images} images, {len(targets)} targets read as BOP specifies")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        fail("usage: check_bop_layout.py BOP_ROOT")
    main(sys.argv[1])

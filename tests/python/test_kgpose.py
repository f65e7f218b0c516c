"""The Python module kgpose under Debian's python3: predict on a frame held in NumPy arrays, evaluate a BOP CSV
(equal to kgpose_eval's JSON), and errors as kgpose.Error with kgpose's messages.

Usage: test_kgpose.py BUILD_DIR SOURCE_DIR   (ctest's PythonModule)
"""
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

build, source = sys.argv[1], sys.argv[2]
sys.path.insert(0, os.path.join(build, "python"))
import kgpose  # noqa: E402

bin_dir = os.path.join(build, "bin")


def run(*args):
    r = subprocess.run([os.path.join(bin_dir, args[0]), *args[1:]], capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"{args[0]} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}")
    return r


def check(cond, what):
    if not cond:
        raise SystemExit("FAILED: " + what)


def expect_error(fn, fragment):
    try:
        fn()
    except kgpose.Error as e:
        check(fragment in str(e), f"error message {str(e)!r} names {fragment!r}")
        check(isinstance(e, RuntimeError), "kgpose.Error is a RuntimeError")
        return
    raise SystemExit(f"FAILED: no kgpose.Error naming {fragment!r}")


with tempfile.TemporaryDirectory() as tmp:
    root = os.path.join(tmp, "ds")
    run("kgpose_synth", "--out", root, "--sequences", "3", "--frames", "1", "--width", "80", "--height", "64",
        "--classes", "2,5,13", "--objects-per-frame", "2", "--test-sequences", "1", "--threads", "1", "--quiet")
    run_dir = os.path.join(tmp, "run")
    run("kgpose_train", "--config", os.path.join(source, "configs", "tiny.yaml"), "--set", "data.root=" + root,
        "--set", "train.max_steps=2", "--run-dir", run_dir)
    ckpt = os.path.join(run_dir, "checkpoints", "step-000000002")
    check(os.path.isfile(os.path.join(ckpt, "state.json")), "a checkpoint after 2 steps")

    # predict: a synthetic frame as arrays (a plane at 0.8 m with a box in front), uint16 and float32 depth.
    kgpose.set_num_threads(1)
    model = kgpose.Model(ckpt)
    check(model.step == 2, "Model.step")
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, size=(64, 80, 3), dtype=np.uint8)
    depth = np.full((64, 80), 8000, dtype=np.uint16)
    depth[20:40, 30:50] = 7000
    K = np.array([[133.0, 0, 39.5], [0, 133.0, 31.5], [0, 0, 1]])
    dets = model.predict(rgb, depth, K, depth_scale=10000.0)
    check(isinstance(dets, list), "predict returns a list")
    for d in dets:
        check(set(d) >= {"class_id", "name", "R", "t", "score", "num_points"}, f"detection keys {sorted(d)}")
        check(d["R"].shape == (3, 3) and d["t"].shape == (3,), "R (3, 3) and t (3,) arrays")
        check(abs(np.linalg.det(d["R"]) - 1) < 1e-4, "R is a rotation")
        check(1 <= d["class_id"] <= 21 and 0 <= d["score"] <= 1, "class id and score in range")
    dets_m = model.predict(rgb, depth.astype(np.float32) / 10000.0, K)
    check([d["class_id"] for d in dets_m] == [d["class_id"] for d in dets], "float32 metres give the same classes")
    for a, b in zip(dets, dets_m):
        check(np.allclose(a["t"], b["t"], atol=1e-6), "float32 metres give the same translations")

    # errors carry kgpose's messages
    expect_error(lambda: model.predict(rgb[:, :, 0], depth, K), "rgb must be a uint8 array (H, W, 3)")
    expect_error(lambda: model.predict(rgb, depth[:10], K), "depth must be (H, W) = (64, 80)")
    expect_error(lambda: model.predict(rgb, depth.astype(np.int32), K), "uint16 (raw units, with depth_scale)")
    expect_error(lambda: model.predict(rgb, depth, np.eye(2)), "K must be a (3, 3) array")
    expect_error(lambda: model.predict(rgb, depth, K, depth_scale=0), "depth_scale must be > 0")
    expect_error(lambda: kgpose.Model(os.path.join(tmp, "nowhere")), "nowhere")

    # evaluate: the baseline's CSV, the same report as kgpose_eval's JSON
    csv = os.path.join(tmp, "baseline.csv")
    run("kgpose_baseline", "--dataset", root, "--split", "keyframe", "--out", csv)
    report = kgpose.evaluate(csv, root, "keyframe")
    out = os.path.join(tmp, "report.json")
    run("kgpose_eval", "--predictions", csv, "--dataset", root, "--split", "keyframe", "--out", out)
    with open(out) as f:
        want = json.load(f)
    check(report["all"] == want["all"] and report["mean"] == want["mean"], "evaluate equals kgpose_eval's JSON")
    check(0 < report["all"]["adds_auc"] <= 100, "an ADD-S AUC in (0, 100]")
    expect_error(lambda: kgpose.evaluate(csv, root, "keyframe", "nope"), "nope")
    expect_error(lambda: kgpose.evaluate(os.path.join(tmp, "missing.csv"), root, "keyframe"), "missing.csv")
print("test_kgpose.py: all checks passed")

#!/usr/bin/env bash
# The README's main command: install dependencies, build, generate the built-in synthetic YCB-Video-format
# dataset, train KGpose on it (configs/synthetic.yaml, bounded by its train.max_minutes), evaluate the trained
# checkpoint on the held-out sequences, print the per-class table beside the untrained network and the trivial
# centroid baseline, and write overlay images.
#
# Usage: scripts/demo.sh [OUT_DIR]     (default: ./demo)
#   DEMO_MINUTES                        training budget in minutes (default: the config's train.max_minutes)
#   KG_DEMO_SEQUENCES / KG_DEMO_FRAMES  size of the generated dataset (default 896 scenes x 1 frame: many
#                                       different scenes teach more than several views of a few, docs/decisions.md)
#   KG_DEMO_VAL / KG_DEMO_TEST          of those, the validation and held-out test sequences (default 32 / 64)
#   KG_DEMO_CONFIG                      training config (default configs/synthetic.yaml)
#   KG_BUILD_DIR                        build directory (default ./build)
#   KG_DEMO_SKIP_INSTALL=1              skip scripts/install_deps.sh (dependencies already installed)
# Running it again reuses the dataset and continues the training run in OUT_DIR/run (--resume auto) with a
# fresh time budget; delete OUT_DIR/run to start over. Ctrl-C during training saves a checkpoint and stops.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="$(mkdir -p "${1:-$here/demo}" && cd "${1:-$here/demo}" && pwd)"
build="${KG_BUILD_DIR:-$here/build}"
bin="$build/bin"
seqs="${KG_DEMO_SEQUENCES:-896}"
frames="${KG_DEMO_FRAMES:-1}"
val_seqs="${KG_DEMO_VAL:-32}"
test_seqs="${KG_DEMO_TEST:-64}"
config="${KG_DEMO_CONFIG:-$here/configs/synthetic.yaml}"

# The frame size the config trains at (data.image_width x data.image_height, input_scale 1).
config_value() { sed -n "s/^  $1: *\([0-9.]*\).*/\1/p" "$config" | head -n 1; }
width="$(config_value image_width)"
height="$(config_value image_height)"

echo "== 1/7 dependencies"
if [ "${KG_DEMO_SKIP_INSTALL:-0}" = 1 ]; then
  echo "   (skipped: KG_DEMO_SKIP_INSTALL=1)"
else
  bash "$here/scripts/install_deps.sh"
fi

echo "== 2/7 build ($build)"
cmake -S "$here" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo > /dev/null
# Only the programs the demo runs (scripts/test.sh builds and runs the tests).
cmake --build "$build" -j "$(nproc)" --target kgpose_synth kgpose_train kgpose_eval kgpose_baseline

root="$out/ycb_synth"
echo "== 3/7 synthetic dataset ($root: $seqs sequences x $frames frames, ${width}x${height}; the last $test_seqs held out, $val_seqs before them for validation)"
if [ -f "$root/image_sets/keyframe.txt" ]; then
  echo "   (already there; delete $root to regenerate)"
else
  "$bin/kgpose_synth" --out "$root" --sequences "$seqs" --frames "$frames" --seed 0 --test-sequences "$test_seqs" \
    --val-sequences "$val_seqs" \
    --width "$width" --height "$height"
fi

run="$out/run"
echo "== 4/7 training ($config -> $run)"
train_args=(--config "$config" --set "data.root=$root" --run-dir "$run")
if [ -n "${DEMO_MINUTES:-}" ]; then
  train_args+=(--set "train.max_minutes=$DEMO_MINUTES")
fi
if compgen -G "$run/checkpoints/step-*/state.json" > /dev/null; then
  echo "   (continuing the run in $run; delete it to start over)"
  train_args+=(--resume auto)
fi
status=0
"$bin/kgpose_train" "${train_args[@]}" || status=$?
if [ "$status" -ne 0 ]; then
  echo "kgpose_train exited with $status (130: interrupted, 3: non-finite loss); stopping the demo." >&2
  exit "$status"
fi
# The best validation checkpoint when there is one, else the newest step checkpoint.
ckpt="$run/checkpoints/best"
if [ ! -f "$ckpt/state.json" ]; then
  ckpt="$(ls -d "$run"/checkpoints/step-* | sort | tail -n 1)"
fi

echo "== 5/7 baseline on the held-out keyframes (translation = centroid of the labelled depth pixels, R = identity)"
"$bin/kgpose_baseline" --dataset "$root" --split keyframe --out "$out/baseline_predictions.csv"
"$bin/kgpose_eval" --predictions "$out/baseline_predictions.csv" --dataset "$root" --split keyframe \
  --out "$out/baseline_report.json" --csv "$out/baseline_report.csv" > "$out/baseline_table.txt"

echo "== 6/7 the untrained network (the initialisation training started from) on the held-out keyframes"
"$bin/kgpose_eval" --untrained --config "$config" --set "data.root=$root" --split keyframe \
  --out "$out/untrained_report.json" > "$out/untrained_table.txt"

echo "== 7/7 KGpose ($ckpt) on the held-out keyframes"
"$bin/kgpose_eval" --checkpoint "$ckpt" --dataset "$root" --split keyframe \
  --out "$out/report.json" --csv "$out/report.csv" --curves "$out/curves.png" \
  --save-predictions "$out/predictions.csv" --overlays "$out/overlays" --overlay-limit 8 > "$out/model_table.txt"
# The network's own poses, without the config's ICP refinement (eval.icp_iterations), for comparison.
"$bin/kgpose_eval" --checkpoint "$ckpt" --dataset "$root" --split keyframe --set eval.icp_iterations=0 \
  --out "$out/report_no_icp.json" > "$out/model_table_no_icp.txt"

echo
echo "Baseline (centroid translation, identity rotation):"
cat "$out/baseline_table.txt"
echo
echo "Untrained network (the config's seed, as training starts):"
grep -E "ALL instances pooled|missed objects" "$out/untrained_table.txt" || cat "$out/untrained_table.txt"
echo
echo "KGpose, trained checkpoint $ckpt:"
cat "$out/model_table.txt"
echo
echo "The same checkpoint, the network's poses without ICP refinement (--set eval.icp_iterations=0):"
grep -E "ALL instances pooled|pose errors of" "$out/model_table_no_icp.txt" || cat "$out/model_table_no_icp.txt"
echo
echo "Run: $run (metrics.jsonl, TensorBoard: tensorboard --logdir $run/tb)"
echo "Report: $out/report.json, curves: $out/curves.png, overlays: $out/overlays/"

#!/usr/bin/env bash
# The README's main command: install dependencies, build, generate the built-in synthetic YCB-Video-format
# dataset, train KGpose on it (not available yet: until then the trivial centroid baseline is scored),
# evaluate on the held-out sequences and print the table.
#
# Usage: scripts/demo.sh [OUT_DIR]     (default: ./demo)
#   KG_DEMO_SEQUENCES / KG_DEMO_FRAMES  size of the generated dataset (default 8 sequences x 20 frames)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="$(mkdir -p "${1:-$here/demo}" && cd "${1:-$here/demo}" && pwd)"
build="$here/build"
bin="$build/bin"
seqs="${KG_DEMO_SEQUENCES:-8}"
frames="${KG_DEMO_FRAMES:-20}"

echo "== 1/5 dependencies"
bash "$here/scripts/install_deps.sh"

echo "== 2/5 build ($build)"
cmake -S "$here" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo > /dev/null
# Only the programs the demo runs (scripts/test.sh builds and runs the tests).
cmake --build "$build" -j "$(nproc)" --target kgpose_synth kgpose_baseline kgpose_eval

root="$out/ycb_synth"
echo "== 3/5 synthetic dataset ($root: $seqs sequences x $frames frames, 640x480, the last 2 sequences held out)"
if [ -f "$root/image_sets/keyframe.txt" ]; then
  echo "   (already there; delete $root to regenerate)"
else
  "$bin/kgpose_synth" --out "$root" --sequences "$seqs" --frames "$frames" --seed 0 --test-sequences 2
fi

echo "== 4/5 training"
preds="$out/predictions.csv"
echo "   Not available yet: the KGpose network and kgpose_train are still being written (issues 4 and 7)."
echo "   Scoring the trivial reference method instead: translation = centroid of the object's depth pixels"
echo "   under the ground-truth label image, rotation = identity."
"$bin/kgpose_baseline" --dataset "$root" --split keyframe --out "$preds"

echo "== 5/5 evaluation (held-out keyframes)"
"$bin/kgpose_eval" --predictions "$preds" --dataset "$root" --split keyframe \
  --out "$out/report.json" --csv "$out/report.csv" --curves "$out/curves.png" \
  --overlays "$out/overlays" --overlay-limit 8
echo
echo "Report: $out/report.json, curves: $out/curves.png, overlays: $out/overlays/"

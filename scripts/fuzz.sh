#!/usr/bin/env bash
# Fuzzes the parsers (fuzz/fuzz_*.cpp) from seed corpora made with the synthetic generator.
#   scripts/fuzz.sh [--runs N] [--seconds S] [--targets "meta png ..."] [--build DIR] [--no-build]
#       libFuzzer builds (clang 14, ASan + UBSan) in DIR (default build-fuzz), each target run for N executions
#       (default 1000000) or S seconds (default 1800), whichever comes first, from its seeds and the regression
#       inputs of tests/fixtures/fuzz/<target>; --no-build runs the programs already in DIR (two runs sharing
#       one build); findings (crash-*, leak-*, timeout-*) are left in DIR/fuzz-out/<target>.
#       A single allocation above 2 GB returns null, as under a memory limit (libmatio allocates what a damaged
#       file declares, then reports the failure); fuzz/lsan.supp names the one library leak that is not ours.
#   scripts/fuzz.sh --smoke BUILD_DIR [--mutations M]
#       the replay programs of an ordinary build (BUILD_DIR/bin/fuzz) over the seeds and M (default 200)
#       deterministic mutations of each: the test suite's smoke run, seconds per target.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
mode=fuzz build_it=1 runs=1000000 seconds=1800 mutations=200 build="$here/build-fuzz"
targets="meta png xyz split config bop_csv safetensors state_json mesh"
while [ $# -gt 0 ]; do
  case "$1" in
    --smoke) mode=smoke; build="${2:?--smoke needs the build folder}"; shift ;;
    --runs) runs="${2:?}"; shift ;;
    --seconds) seconds="${2:?}"; shift ;;
    --mutations) mutations="${2:?}"; shift ;;
    --targets) targets="${2:?}"; shift ;;
    --build) build="${2:?}"; shift ;;
    --no-build) build_it=0 ;;
    *) echo "fuzz.sh: unknown option '$1'" >&2; exit 2 ;;
  esac
  shift
done

if [ "$mode" = fuzz ] && [ "$build_it" = 1 ]; then
  bash "$here/scripts/install_deps.sh" --with-fuzz
  CC=clang-14 CXX=clang++-14 cmake -S "$here" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DKG_SANITIZE=ON -DKG_FUZZ=ON -DKG_BUILD_TESTS=OFF
  cmake --build "$build" -j "$(nproc)" --target kgpose_synth $(for t in $targets; do echo "kg_fuzz_$t"; done)
fi
synth="$build/bin/kgpose_synth"
[ -x "$synth" ] || { echo "fuzz.sh: no $synth (build kgpose_synth first)" >&2; exit 1; }

# Seeds: one small generated frame (meta.mat, the three PNGs, -box.txt, split lists, model points, keypoints,
# the mesh), the repository's configs, and hand-written CSV, safetensors and state.json patches.
seeds="$(mktemp -d)"
trap 'rm -rf "$seeds"' EXIT
"$synth" --out "$seeds/ds" --sequences 2 --frames 1 --width 64 --height 48 --classes 1,10 --objects-per-frame 2 \
  --test-sequences 1 --threads 1 --quiet
for t in $targets; do
  mkdir -p "$seeds/$t"
  # Inputs that once made a target fail (tests/fixtures/fuzz/<target>): replayed by the smoke run too.
  if [ -d "$here/tests/fixtures/fuzz/$t" ]; then cp "$here/tests/fixtures/fuzz/$t/"* "$seeds/$t/"; fi
done
frame="$seeds/ds/data/0000/000001"
[ -d "$seeds/meta" ] && cp "$frame-meta.mat" "$seeds/meta/"
if [ -d "$seeds/png" ]; then
  for k in color depth label; do cp "$frame-$k.png" "$seeds/png/$k.png"; done
fi
if [ -d "$seeds/xyz" ]; then
  head -n 40 "$seeds/ds/models/002_master_chef_can/points.xyz" > "$seeds/xyz/points.xyz"
  cp "$seeds/ds/keypoints/002_master_chef_can_8_kps.txt" "$seeds/xyz/kps.txt"
fi
if [ -d "$seeds/split" ]; then
  cp "$seeds/ds/image_sets/"*.txt "$seeds/split/"
  cp "$frame-box.txt" "$seeds/split/box.txt"
  printf 'data/0000/000001\ndata_syn/000004\n' > "$seeds/split/mixed.txt"
fi
[ -d "$seeds/config" ] && cp "$here/configs/"*.yaml "$seeds/config/"
if [ -d "$seeds/bop_csv" ]; then
  printf 'scene_id,im_id,obj_id,score,R,t,time\n48,1,2,0.9,1 0 0 0 1 0 0 0 1,10 -20 800,0.1\n48,1,11,1,0 -1 0 1 0 0 0 0 1,0 0 650.5,0.1\n' \
    > "$seeds/bop_csv/two.csv"
fi
if [ -d "$seeds/safetensors" ]; then
  python3 - "$seeds/safetensors/two.safetensors" <<'PY'
import json, struct, sys
h = json.dumps({"__metadata__": {"kind": "seed"},
                "w": {"dtype": "F32", "shape": [2, 2], "data_offsets": [0, 16]},
                "n": {"dtype": "I64", "shape": [1], "data_offsets": [16, 24]}}).encode()
with open(sys.argv[1], "wb") as f:
    f.write(struct.pack("<Q", len(h)) + h + struct.pack("<4f", 1, 2, 3, 4) + struct.pack("<q", 7))
PY
fi
if [ -d "$seeds/state_json" ]; then
  echo '{"step": 10}' > "$seeds/state_json/step.json"
  echo '{"epoch": 1, "extra": {"best_step": 10, "world_size": 1}}' > "$seeds/state_json/extra.json"
  echo '{"rngs": {"data": "0 1 2"}}' > "$seeds/state_json/rng.json"
  echo '{"step": 10' > "$seeds/state_json/broken.json"
fi
if [ -d "$seeds/mesh" ]; then
  printf 'v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\nf 1 2 4\nf 2 3 4\nf 1 3 4\n' \
    > "$seeds/mesh/tetra.obj"
  head -n 60 "$seeds/ds/models/011_banana/textured.obj" > "$seeds/mesh/banana_head.obj"
fi

status=0
for t in $targets; do
  if [ "$mode" = smoke ]; then
    "$build/bin/fuzz/kg_fuzz_replay_$t" --mutations "$mutations" "$seeds/$t" || status=1
  else
    out="$build/fuzz-out/$t"
    mkdir -p "$out/corpus"
    cp -n "$seeds/$t/"* "$out/corpus/" 2>/dev/null || true
    echo "fuzz.sh: $t, $runs executions or $seconds s"
    (cd "$out" && ASAN_OPTIONS="allocator_may_return_null=1:max_allocation_size_mb=2048" LSAN_OPTIONS="suppressions=$here/fuzz/lsan.supp" \
      "$build/bin/fuzz/kg_fuzz_$t" -runs="$runs" -max_total_time="$seconds" -max_len=65536 -timeout=10 \
      -rss_limit_mb=4096 -print_final_stats=1 corpus 2>&1 | tail -n 15) || status=1
  fi
done
exit $status

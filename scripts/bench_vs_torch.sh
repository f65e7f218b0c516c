#!/usr/bin/env bash
# kgpose vs PyTorch on the same KGposeNet weights and inputs (issue 9): for each preset, dumps seeded weights and
# random valid inputs with kgpose_reference_dump, times kgpose (--bench) and the PyTorch statement
# scripts/reference/kgpose_torch.py (bench) twice - as installed, and with its best allocator settings (jemalloc
# preloaded with MALLOC_CONF, OPENBLAS_CORETYPE unset) - and prints forward (network + losses), forward+backward
# and full training step (AdamW) median wall times, peak memory and the ratio kgpose / PyTorch, taken against the
# faster of the two PyTorch runs. Both sides use THREADS threads (torch.set_num_threads / kg::set_num_threads).
#
# Usage: scripts/bench_vs_torch.sh [BUILD_DIR]        (default: build; needs BUILD_DIR/bin/kgpose_reference_dump)
# Env:   PRESETS="small paper"  ITERS_small=5  ITERS_paper=2  BATCH_small=4  BATCH_paper=1  THREADS=2
#        KEEP=DIR (keep the dumps and JSON results there instead of a temp dir)
# Needs Debian's python3-torch and libjemalloc2 (scripts/install_deps.sh --with-torch).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${1:-$here/build}"
dump="$build/bin/kgpose_reference_dump"
py=/usr/bin/python3
presets="${PRESETS:-small paper}"
threads="${THREADS:-2}"
jemalloc=/usr/lib/x86_64-linux-gnu/libjemalloc.so.2
# jemalloc as PyTorch's CPU tuning guides set it: keep freed pages (no decay back to the OS), background purging
# thread, transparent huge pages for metadata; oversize_threshold:1 sends large blocks to their own arena.
malloc_conf="oversize_threshold:1,background_thread:true,metadata_thp:auto,dirty_decay_ms:-1,muzzy_decay_ms:-1"

[ -x "$dump" ] || { echo "bench_vs_torch.sh: $dump not found (ninja -C $build kgpose_reference_dump)" >&2; exit 2; }
"$py" -c "import torch" 2>/dev/null || { echo "bench_vs_torch.sh: $py cannot import torch (scripts/install_deps.sh --with-torch)" >&2; exit 2; }
[ -f "$jemalloc" ] || { echo "bench_vs_torch.sh: $jemalloc missing (scripts/install_deps.sh --with-torch)" >&2; exit 2; }

if [ -n "${KEEP:-}" ]; then work="$KEEP"; mkdir -p "$work"; else work="$(mktemp -d)"; trap 'rm -rf "$work"' EXIT; fi

for p in $presets; do
  iv="ITERS_$p"; bv="BATCH_$p"
  iters="${!iv:-$([ "$p" = paper ] && echo 2 || echo 5)}"
  batch="${!bv:-$([ "$p" = paper ] && echo 1 || echo 4)}"
  d="$work/$p"
  echo "== $p: batch $batch, $iters iterations, $threads threads ($(date -u +%FT%TZ), load $(cut -d' ' -f1-3 /proc/loadavg))" >&2
  "$dump" --preset "$p" --batch "$batch" --out "$d" --threads "$threads" --bench "$iters" > "$d.kgpose.json"
  "$py" "$here/scripts/reference/kgpose_torch.py" bench "$d" --iters "$iters" --threads "$threads" > "$d.torch_installed.json"
  env -u OPENBLAS_CORETYPE LD_PRELOAD="$jemalloc" MALLOC_CONF="$malloc_conf" \
    "$py" "$here/scripts/reference/kgpose_torch.py" bench "$d" --iters "$iters" --threads "$threads" > "$d.torch_tuned.json"
  [ -n "${KEEP:-}" ] || rm -f "$d"/*.safetensors
done

"$py" - "$work" $presets <<'EOF'
import json, sys
work, presets = sys.argv[1], sys.argv[2:]
phases = [("forward", "forward"), ("forward_backward", "fwd+bwd"), ("train_step", "train step")]
mib = lambda b: b / 2**20
print(f"{'preset':<7} {'phase':<11} {'kgpose s':>9} {'torch s':>9} {'torch+je s':>10} {'ratio':>6}   (median wall; ratio = kgpose / faster torch)")
for p in presets:
    k, ti, tt = (json.load(open(f"{work}/{p}.{n}.json")) for n in ("kgpose", "torch_installed", "torch_tuned"))
    for key, label in phases:
        a, b, c = k[key]["median_s"], ti[key]["median_s"], tt[key]["median_s"]
        print(f"{p:<7} {label:<11} {a:9.4f} {b:9.4f} {c:10.4f} {a / min(b, c):6.3f}")
    print(f"{p:<7} {'cpu step':<11} {k['train_step']['cpu_median_s']:9.4f} {ti['train_step']['cpu_median_s']:9.4f} "
          f"{tt['train_step']['cpu_median_s']:10.4f} {k['train_step']['cpu_median_s'] / min(ti['train_step']['cpu_median_s'], tt['train_step']['cpu_median_s']):6.3f}   (process CPU s)")
    print(f"{p:<7} {'peak MiB':<11} {mib(k['maxrss_bytes']):9.0f} {mib(ti['maxrss_bytes']):9.0f} {mib(tt['maxrss_bytes']):10.0f} "
          f"{k['maxrss_bytes'] / min(ti['maxrss_bytes'], tt['maxrss_bytes']):6.3f}   (maxrss; kgpose allocator peak "
          f"{mib(k['peak_allocator_bytes']):.0f} MiB)")
    print(f"{p:<7} {'peak-base':<11} {mib(k['maxrss_bytes'] - k['rss_before_bytes']):9.0f} "
          f"{mib(ti['maxrss_bytes'] - ti['rss_before_bytes']):9.0f} {mib(tt['maxrss_bytes'] - tt['rss_before_bytes']):10.0f}"
          f"          (maxrss minus RSS after loading weights and inputs)")
    print(f"{p:<7} batch {k['batch']}, threads kgpose {k['threads']} torch {ti['threads']}, iterations {k['train_step']['n']}")
EOF

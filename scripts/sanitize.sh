#!/usr/bin/env bash
# The unit tests under AddressSanitizer + UndefinedBehaviorSanitizer (KG_SANITIZE: GCC, -O2 -g, every report
# stops the program), so that a memory error, a leak or undefined behaviour fails the run. CI runs it after the
# main suite (.ci/run).
#   scripts/sanitize.sh [BUILD_DIR]   (default: build-asan). KG_JOBS sets the build and test parallelism.
# Every test runs except the four long learning / fault runs (ctest -E below: RotationOracle, CropPretraining,
# ConcurrentCropStream, SigkillResume: minutes each under the sanitizers, on code the quick trainer, resume and
# checkpoint tests also run); every parser, checkpoint, config and fuzz-replay test is included. MPI is off (Open
# MPI's own allocations would be reported as leaks).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${1:-$here/build-asan}"
jobs="${KG_JOBS:-$(nproc)}"

bash "$here/scripts/install_deps.sh"
# No benchmarks and no Python module (a sanitized shared object needs the runtime preloaded into python3).
cmake -S "$here" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DKG_BUILD_TESTS=ON -DKG_SANITIZE=ON \
  -DKG_BUILD_BENCH=OFF -DKG_PYTHON=OFF -DKG_WITH_MPI=OFF
cmake --build "$build" -j "$jobs"
# As in scripts/fuzz.sh: an allocation above 2 GB returns null, as under a memory limit (libmatio allocates what a
# damaged file declares), and fuzz/lsan.supp names the one third-party leak (OpenImageIO's PNG errors).
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1:detect_stack_use_after_return=1:allocator_may_return_null=1:max_allocation_size_mb=2048"
export LSAN_OPTIONS="suppressions=$here/fuzz/lsan.supp"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
# Several sanitized test programs at once on a small machine: keep each one's OpenMP threads from spinning.
export OMP_WAIT_POLICY=PASSIVE
cd "$build"
ctest --output-on-failure -j "$jobs" --timeout 1800 \
  -E '^(RotationOracle|CropPretraining|ConcurrentCropStream|SigkillResume)\.'

#!/usr/bin/env bash
# The README's test command: install dependencies, configure, build (Release with debug info), run ctest.
# Usage: scripts/test.sh [BUILD_DIR]   (default: build). KG_JOBS sets the build parallelism.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${1:-$here/build}"
jobs="${KG_JOBS:-$(nproc)}"

# --with-torch: the PyTorch parity test (tests/train/test_torch_parity.cpp) needs Debian's python3-torch.
bash "$here/scripts/install_deps.sh" --with-torch
cmake -S "$here" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DKG_BUILD_TESTS=ON
cmake --build "$build" -j "$jobs"
cd "$build"
ctest --output-on-failure -j "$jobs" --timeout 900

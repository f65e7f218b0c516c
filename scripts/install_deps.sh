#!/usr/bin/env bash
# Installs every Debian package kgpose needs to build, test and run. Idempotent and non-interactive.
# Usage: scripts/install_deps.sh [--with-torch] [--with-fuzz]
#   --with-torch  also installs Debian's python3-torch/torchvision/scipy, used only by the fixture
#                 generators and the PyTorch comparison scripts (never by the product or CI tests), and
#                 libjemalloc2 (the allocator scripts/bench_vs_torch.sh preloads for PyTorch's best run) and
#                 libopenblas0-pthread (without it Debian's torch runs matmul/bmm on the netlib reference BLAS,
#                 ~0.7 GFLOP/s: no fair comparison).
#   --with-fuzz   also installs clang 14 with libFuzzer and the sanitizer runtimes and its OpenMP (scripts/fuzz.sh).
set -euo pipefail

with_torch=0
with_fuzz=0
for a in "$@"; do
  case "$a" in
    --with-torch) with_torch=1 ;;
    --with-fuzz) with_fuzz=1 ;;
    *) echo "install_deps.sh: unknown option '$a' (expected --with-torch or --with-fuzz)" >&2; exit 2 ;;
  esac
done

pkgs=(
  build-essential cmake ninja-build pkg-config git
  libeigen3-dev
  libopencv-dev
  libopenimageio-dev
  libnanoflann-dev
  libassimp-dev
  libmatio-dev
  libyaml-cpp-dev
  libcli11-dev
  nlohmann-json3-dev
  libgtest-dev libgmock-dev
  libbenchmark-dev
  libopenmpi-dev openmpi-bin
  python3 python3-numpy python3-pil python3-dev pybind11-dev
)
if [ "$with_torch" = 1 ]; then
  pkgs+=(python3-torch python3-torchvision python3-scipy libjemalloc2 libopenblas0-pthread)
fi
if [ "$with_fuzz" = 1 ]; then
  pkgs+=(clang-14 libclang-rt-14-dev libomp-14-dev)
fi

SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi

missing=()
for p in "${pkgs[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install_deps.sh: all ${#pkgs[@]} packages already installed"
  exit 0
fi

echo "install_deps.sh: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
$SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"

// Helpers shared by the kernel tests: the ISAs to test, seeded random buffers, misaligned copies.
#pragma once

#include <gtest/gtest.h>
#include <unistd.h>

#include <array>
#include <cstdint>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "core/kernels/kernels.h"

namespace kg::test {

inline const Isa kAllIsas[] = {Isa::scalar, Isa::avx2, Isa::avx512};

/// Vector width in floats of an ISA (1 for scalar, whose "tails" are then trivial).
inline int64_t isa_width(Isa isa) { return isa == Isa::avx512 ? 16 : isa == Isa::avx2 ? 8 : 4; }

/// The sizes every elementwise kernel is tested at: 1, W-1, W, W+1, 3W+5 (plus a long one).
inline std::vector<int64_t> tail_sizes(Isa isa) {
  const int64_t w = isa_width(isa);
  return {1, w - 1, w, w + 1, 3 * w + 5, 1000};
}

inline std::vector<float> random_floats(int64_t n, float lo, float hi, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> d(lo, hi);
  std::vector<float> v(static_cast<size_t>(n));
  for (auto& x : v) x = d(rng);
  return v;
}

/// A buffer whose data() + 1 is misaligned by one float relative to a 64-byte boundary.
struct Misaligned {
  std::vector<float> storage;
  float* p = nullptr;
  explicit Misaligned(const std::vector<float>& v) : storage(v.size() + 32) {
    auto addr = reinterpret_cast<uintptr_t>(storage.data());
    const uintptr_t aligned = (addr + 63) / 64 * 64;
    p = reinterpret_cast<float*>(aligned) + 1;
    std::copy(v.begin(), v.end(), p);
  }
};

/// Runs this test binary again as `env_assignment` (e.g. "KG_ISA=scalar") ... --gtest_filter=filter,
/// returning its output (stdout and stderr) and setting *status to pclose's status (-1 if it could not be
/// started).
inline std::string run_self(const std::string& env_assignment, const std::string& filter, int* status) {
  *status = -1;
  char self[4096] = {};
  const ssize_t len = readlink("/proc/self/exe", self, sizeof(self) - 1);
  if (len <= 0) return "";
  const std::string cmd = env_assignment + " '" + std::string(self, static_cast<size_t>(len)) +
                          "' --gtest_filter=" + filter + " 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return "";
  std::string out;
  std::array<char, 512> buf{};
  while (fgets(buf.data(), static_cast<int>(buf.size()), p)) out += buf.data();
  *status = pclose(p);
  return out;
}

}  // namespace kg::test

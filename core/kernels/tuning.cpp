#include "core/kernels/tuning.h"

#include <cstdio>
#include <cstdlib>
#include <cstring>

namespace kg::kernels_detail {
namespace {

// KG_CONV_WINOGRAD=0 switches Winograd off for the process (e.g. to compare with the direct paths' rounding).
bool winograd_from_env() {
  const char* env = std::getenv("KG_CONV_WINOGRAD");
  if (!env || !*env || std::strcmp(env, "1") == 0) return true;
  if (std::strcmp(env, "0") == 0) return false;
  std::fprintf(stderr, "kgpose: ignoring KG_CONV_WINOGRAD=%s (expected 0 or 1); Winograd stays on\n", env);
  return true;
}

KernelTuning initial_tuning() {
  KernelTuning t;
  t.conv_winograd = winograd_from_env();
  return t;
}

}  // namespace

KernelTuning& kernel_tuning() {
  static KernelTuning t = initial_tuning();
  return t;
}

}  // namespace kg::kernels_detail

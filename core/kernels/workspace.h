// Per-thread scratch buffers for the kernels (GEMM packing, conv columns). Each (thread, slot) keeps one
// 64-byte aligned buffer that only grows, so steady-state calls touch no fresh pages (a first touch costs
// about 10 us per 4 KiB on the target machine). Internal to core/kernels.
#pragma once

#include <cstddef>

namespace kg::kernels_detail {

enum class WorkspaceSlot {
  gemm_a = 0,
  gemm_b = 1,
  conv_col = 2,
  conv_acc = 3,
  conv_w = 4,
  conv_wflip = 5,
  gemm_a_all = 6,
  gemm_c = 7,
  count = 8
};

/// A buffer of at least n floats for this thread and slot, valid until the next call with the same slot on
/// this thread. Contents are unspecified.
float* workspace(WorkspaceSlot slot, size_t n);

}  // namespace kg::kernels_detail

// Alternative AVX-512 SGEMM micro-kernel tiles, for the micro-kernel benchmark (bench_gemm.cpp) and the test
// that the kernel table's two-step loop equals a one-step one (test_gemm.cpp). Not part of the product.
#pragma once

#include "core/kernels/kernel_abi.h"

namespace kg::kernels_detail {

/// Replaces the tile, blocking and micro-kernel of `uk` by candidate `index` (0 is the kernel table's 14 x
/// 32; 7 the same tile one depth step an iteration); the rest of `uk` is kept, its row-count and indirect
/// variants only for the same tile. False past the last candidate, or when the build has no AVX-512 kernels.
/// Only call when isa_supported(Isa::avx512).
bool gemm_ukernel_candidate_avx512(int index, GemmUkernel& uk);

}  // namespace kg::kernels_detail

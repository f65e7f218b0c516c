// avx2 GEMM packing (plain matrices, both transposes, and implicit im2col): simd_pack.inc on avx2 primitives.
#include <immintrin.h>

#include <cstdint>

#include "core/kernels/kernel_abi.h"

namespace kg::kernels_detail {
namespace {

#include "core/kernels/avx2/simd_prims_avx2.inc"
#include "core/kernels/simd_pack.inc"

}  // namespace

void fill_pack_avx2(GemmUkernel& uk) { fill_pack_fns(uk); }

}  // namespace kg::kernels_detail

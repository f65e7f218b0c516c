// AVX2+FMA normalisation row kernels: simd_norm.inc on the 8-lane primitives (masked tails, no access past
// the end).
#include <immintrin.h>

#include <cstdint>

#include "core/kernels/kernel_abi.h"
#include "core/kernels/kernels.h"

namespace kg::kernels_detail {
namespace {

#include "core/kernels/avx2/simd_prims_avx2.inc"
#include "core/kernels/simd_norm.inc"

}  // namespace

void fill_norm_avx2(KernelTable& t) { fill_norm_table(t); }

}  // namespace kg::kernels_detail

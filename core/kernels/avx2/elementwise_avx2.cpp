// AVX2+FMA elementwise kernels: 8-lane primitives for simd_elementwise.inc; tails use vmaskmov loads/stores
// (no access past the end, no fault on the masked lanes).
#include <immintrin.h>

#include <cstdint>

#include "core/kernels/kernel_abi.h"
#include "core/kernels/kernels.h"

namespace kg::kernels_detail {
namespace {

#include "core/kernels/avx2/simd_prims_avx2.inc"
#include "core/kernels/simd_elementwise.inc"

}  // namespace

void fill_elementwise_avx2(KernelTable& t) { fill_table(t); }

}  // namespace kg::kernels_detail

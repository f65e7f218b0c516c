// AVX-512 (F/BW/DQ/VL) normalisation row kernels: simd_norm.inc on the 16-lane primitives, masked tails.
// GCC 12 warns about the deliberately undefined source vectors inside its own AVX-512 intrinsics.
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <immintrin.h>

#include <cstdint>

#include "core/kernels/kernel_abi.h"
#include "core/kernels/kernels.h"

namespace kg::kernels_detail {
namespace {

#include "core/kernels/avx512/simd_prims_avx512.inc"
#include "core/kernels/simd_norm.inc"

}  // namespace

void fill_norm_avx512(KernelTable& t) { fill_norm_table(t); }

}  // namespace kg::kernels_detail

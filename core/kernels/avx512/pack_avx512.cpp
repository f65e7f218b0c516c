// avx512 GEMM packing (plain matrices, both transposes, and implicit im2col): simd_pack.inc on avx512 primitives.
// GCC 12 warns about the deliberately undefined source vectors inside its own AVX-512 intrinsics.
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <immintrin.h>

#include <cstdint>

#include "core/kernels/isa_fill.h"

namespace kg::kernels_detail {
namespace {

#include "core/kernels/avx512/simd_prims_avx512.inc"
#include "core/kernels/simd_pack.inc"

}  // namespace

void fill_pack_avx512(GemmUkernel& uk) { fill_pack_fns(uk); }

}  // namespace kg::kernels_detail

// Scalar GEMM packing: simd_pack.inc on one-lane primitives (no ISA flags).
#include <cstdint>

#include "core/kernels/kernel_abi.h"

namespace kg::kernels_detail {
namespace {

#include "core/kernels/ref/simd_prims_scalar.inc"
#include "core/kernels/simd_pack.inc"

}  // namespace

void fill_pack_scalar(GemmUkernel& uk) { fill_pack_fns(uk); }

}  // namespace kg::kernels_detail

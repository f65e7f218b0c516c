// The candidate tiles of gemm_candidates.h, on the kernel table's micro-kernel template. Compiled with
// AVX-512 flags when the build has AVX-512 kernels (tests/CMakeLists.txt); otherwise there are no candidates.
#include "gemm_candidates.h"

#if defined(__AVX512F__)
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <immintrin.h>

#include <cstdint>

namespace kg::kernels_detail {
namespace {
#include "core/kernels/avx512/sgemm_tile_avx512.inc"
}  // namespace

bool gemm_ukernel_candidate_avx512(int index, GemmUkernel& uk) {
  struct Tile {
    int mr, nr;
    int64_t mc, kc, nc;
    GemmUkernelFn fn;
  };
  Tile t{};
  switch (index) {
    case 0: t = {14, 32, 14 * 24, 384, 32 * 20, &sgemm_ukernel_avx512<14, 2>}; break;
    case 1: t = {12, 32, 12 * 28, 384, 32 * 20, &sgemm_ukernel_avx512<12, 2>}; break;
    case 2: t = {8, 48, 8 * 40, 384, 48 * 14, &sgemm_ukernel_avx512<8, 3>}; break;
    case 3: t = {6, 64, 6 * 56, 384, 64 * 10, &sgemm_ukernel_avx512<6, 4>}; break;
    case 4: t = {4, 96, 4 * 84, 384, 96 * 7, &sgemm_ukernel_avx512<4, 6>}; break;
    case 5: t = {8, 32, 8 * 42, 384, 32 * 20, &sgemm_ukernel_avx512<8, 2>}; break;
    case 6: t = {16, 16, 16 * 21, 384, 16 * 40, &sgemm_ukernel_avx512<16, 1>}; break;
    case 7: t = {14, 32, 14 * 24, 384, 32 * 20, &sgemm_ukernel_avx512<14, 2, 14, 1>}; break;
    default: return false;
  }
  if (uk.mr != t.mr || uk.nr != t.nr) {
    uk.fn_indirect = nullptr;
    for (int r = 0; r <= kMaxUkernelRows; ++r) {
      uk.fn_rows[r] = nullptr;
      uk.fn_indirect_rows[r] = nullptr;
    }
  }
  uk.mr = t.mr;
  uk.nr = t.nr;
  uk.mc = t.mc;
  uk.kc = t.kc;
  uk.nc = t.nc;
  uk.fn = t.fn;
  return true;
}

}  // namespace kg::kernels_detail
#else
namespace kg::kernels_detail {
bool gemm_ukernel_candidate_avx512(int, GemmUkernel&) { return false; }
}  // namespace kg::kernels_detail
#endif

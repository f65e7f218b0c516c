// AVX-512 (F/BW/DQ/VL) elementwise kernels: 16-lane primitives for simd_elementwise.inc, masked tails.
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
#include "core/kernels/simd_elementwise.inc"

// The scalar table's entry (the ref instantiation, compiled without ISA flags), kept by the fill below: lists
// of more than 16 go there. (Instantiating the ref template in this file could hand AVX-512 code to the
// scalar table through the linker; kernel_abi.h.)
TopkScanFn g_topk_scan_ref = nullptr;

// topk_scan with the list (want <= 16) in registers: distances in one zmm (+inf past the count), columns in
// one zmm of int32. An insertion shifts the lanes above the new entry up by one with a permute and a masked
// blend, instead of a loop of moves over two arrays (the insertions were half of the feature k-NN after
// the filtering compare). Candidates come 16 at a time from one compare against the current worst.
int64_t k_topk_scan(float* ld, int32_t* lj, int64_t cnt, int64_t want, const float* d, int64_t n, int64_t j0,
                    int64_t skip) {
  const float inf = __builtin_inff();
  // Lists over 16 are not the k-NN graph's case (k <= 17); want < 1 is the ref's no-op.
  if (want < 1 || want > 16) return g_topk_scan_ref(ld, lj, cnt, want, d, n, j0, skip);
  const __mmask16 have = static_cast<__mmask16>((1u << cnt) - 1u),
                  keep = static_cast<__mmask16>((1u << want) - 1u);
  __m512 D = _mm512_mask_loadu_ps(_mm512_set1_ps(inf), have, ld);
  __m512i J = _mm512_maskz_loadu_epi32(have, lj);
  const __m512i up =
      _mm512_setr_epi32(0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14);  // lane i <- i - 1
  const __m512i last = _mm512_set1_epi32(static_cast<int>(want - 1));
  float worst = cnt < want ? inf : ld[want - 1];
  for (int64_t q0 = 0; q0 < n; q0 += 16) {
    const int64_t len = n - q0 < 16 ? n - q0 : 16;
    const __mmask16 lanes = static_cast<__mmask16>((1u << len) - 1u);
    const __m512 dv = _mm512_maskz_loadu_ps(lanes, d + q0);
    unsigned m = _mm512_mask_cmp_ps_mask(lanes, dv, _mm512_set1_ps(worst), _CMP_LT_OQ);
    while (m) {
      const int l = __builtin_ctz(m);
      m &= m - 1;
      const float v = d[q0 + l];
      const int64_t j = j0 + q0 + l;
      if (!(v < worst) || j == skip) continue;  // the worst may have dropped since the compare
      // Lanes holding a larger distance (among the kept ones) move up one; the lowest of them takes v.
      const __mmask16 gt =
          static_cast<__mmask16>(_mm512_cmp_ps_mask(D, _mm512_set1_ps(v), _CMP_GT_OQ) & keep);
      const __mmask16 at = static_cast<__mmask16>(gt & (-static_cast<int>(gt)));
      D = _mm512_mask_blend_ps(gt, D, _mm512_permutexvar_ps(up, D));
      J = _mm512_mask_blend_epi32(gt, J, _mm512_permutexvar_epi32(up, J));
      D = _mm512_mask_mov_ps(D, at, _mm512_set1_ps(v));
      J = _mm512_mask_mov_epi32(J, at, _mm512_set1_epi32(static_cast<int>(j)));
      if (cnt < want) ++cnt;
      if (cnt == want) worst = _mm_cvtss_f32(_mm512_castps512_ps128(_mm512_permutexvar_ps(last, D)));
    }
  }
  const __mmask16 out = static_cast<__mmask16>((1u << cnt) - 1u);
  _mm512_mask_storeu_ps(ld, out, D);
  _mm512_mask_storeu_epi32(lj, out, J);
  return cnt;
}

}  // namespace

void fill_elementwise_avx512(KernelTable& t) { fill_table(t); }

void fill_select_avx512(KernelTable& t) {
  g_topk_scan_ref = t.topk_scan;  // the ref's, filled first (dispatch.cpp)
  t.topk_scan = &k_topk_scan;
}

}  // namespace kg::kernels_detail

// AVX-512 dot-product GEMM for a small C over a long depth with both operands contiguous along it (GemmDotFn,
// kernel_abi.h): the weight gradients gy * x^T of narrow layers (C of 4 x 4 to 32 x 32 over 2,048-32,768
// points or pixels). A 4 x 4 tile of C keeps 16 accumulators vectorised along the depth; per 16 depth steps
// it loads 4 rows of A and 4 rows of B (no packing) for 16 FMAs. The packed GEMM spends most of such a call
// on packing and on the unused part of its 14 x 32 tile. The 16 accumulators are summed by a transpose-add
// tree. GCC 12 warns about the deliberately undefined source vectors inside its own AVX-512 intrinsics.
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <immintrin.h>

#include <algorithm>
#include <cstdint>

#include "core/kernels/kernel_abi.h"

namespace kg::kernels_detail {
namespace {

// a[4j + i] holds the partial sums of tile entry (i, j); returns lane 4i + j = the full sum of entry (i, j).
// Level by level: 512 -> 256-bit halves (shuffle_f32x4 0x44 / 0xEE), -> 128-bit quarters (0x88 / 0xDD), then
// pairs of lanes twice (shuffle_ps); after the last level lane 4q + e holds the sum of a[4e + q].
__attribute__((always_inline)) inline __m512 reduce16(const __m512 a[16]) {
  __m512 s[8], t[4], u[2];
#pragma GCC unroll 8
  for (int i = 0; i < 8; ++i)
    s[i] = _mm512_add_ps(_mm512_shuffle_f32x4(a[2 * i], a[2 * i + 1], 0x44),
                         _mm512_shuffle_f32x4(a[2 * i], a[2 * i + 1], 0xEE));
#pragma GCC unroll 4
  for (int j = 0; j < 4; ++j)
    t[j] = _mm512_add_ps(_mm512_shuffle_f32x4(s[2 * j], s[2 * j + 1], 0x88),
                         _mm512_shuffle_f32x4(s[2 * j], s[2 * j + 1], 0xDD));
#pragma GCC unroll 2
  for (int m = 0; m < 2; ++m)
    u[m] = _mm512_add_ps(_mm512_shuffle_ps(t[2 * m], t[2 * m + 1], _MM_SHUFFLE(2, 0, 2, 0)),
                         _mm512_shuffle_ps(t[2 * m], t[2 * m + 1], _MM_SHUFFLE(3, 1, 3, 1)));
  return _mm512_add_ps(_mm512_shuffle_ps(u[0], u[1], _MM_SHUFFLE(2, 0, 2, 0)),
                       _mm512_shuffle_ps(u[0], u[1], _MM_SHUFFLE(3, 1, 3, 1)));
}

// One 4 x 4 tile over depth [0, len): rows a[0..3] and b[0..3]. Adds its sums to c (rows ldc apart); only
// rows x cols entries are written (the other rows repeat the last valid one).
__attribute__((always_inline)) inline void tile4x4(const float* const a[4], const float* const b[4],
                                                   int64_t len, float* c, int64_t ldc, int rows, int cols) {
  __m512 acc[16];
#pragma GCC unroll 16
  for (int i = 0; i < 16; ++i) acc[i] = _mm512_setzero_ps();
  const auto step = [&](int64_t p, __mmask16 m) {
    const __m512 a0 = _mm512_maskz_loadu_ps(m, a[0] + p), a1 = _mm512_maskz_loadu_ps(m, a[1] + p);
    const __m512 a2 = _mm512_maskz_loadu_ps(m, a[2] + p), a3 = _mm512_maskz_loadu_ps(m, a[3] + p);
#pragma GCC unroll 4
    for (int j = 0; j < 4; ++j) {
      const __m512 bv = _mm512_maskz_loadu_ps(m, b[j] + p);
      acc[4 * j + 0] = _mm512_fmadd_ps(a0, bv, acc[4 * j + 0]);
      acc[4 * j + 1] = _mm512_fmadd_ps(a1, bv, acc[4 * j + 1]);
      acc[4 * j + 2] = _mm512_fmadd_ps(a2, bv, acc[4 * j + 2]);
      acc[4 * j + 3] = _mm512_fmadd_ps(a3, bv, acc[4 * j + 3]);
    }
  };
  int64_t p = 0;
  for (; p + 16 <= len; p += 16) step(p, 0xFFFF);
  if (p < len) step(p, static_cast<__mmask16>((1u << (len - p)) - 1));
  const __m512 r = reduce16(acc);
  const __mmask8 m = static_cast<__mmask8>((1u << cols) - 1);
  const __m128 q[4] = {_mm512_extractf32x4_ps(r, 0), _mm512_extractf32x4_ps(r, 1),
                       _mm512_extractf32x4_ps(r, 2), _mm512_extractf32x4_ps(r, 3)};
  for (int i = 0; i < rows; ++i) {
    float* d = c + i * ldc;
    _mm_mask_storeu_ps(d, m, _mm_add_ps(q[i], _mm_maskz_loadu_ps(m, d)));
  }
}

// Depth chunk: every tile of C reads the chunk's rows of A and B (M + N rows of 8 KB), which stay in L2
// between tiles; the per-chunk reduction is ~2 shuffles per accumulator against 128 FMAs.
constexpr int64_t kDotChunk = 2048;

// c (M x N, ldc) += A (M x K, lda) * B^T, B given as N x K (ldb).
void gemm_dot_avx512(int64_t M, int64_t N, int64_t K, const float* A, int64_t lda, const float* B,
                     int64_t ldb, float* c, int64_t ldc) {
  for (int64_t p0 = 0; p0 < K; p0 += kDotChunk) {
    const int64_t len = std::min(kDotChunk, K - p0);
    for (int64_t i0 = 0; i0 < M; i0 += 4) {
      const int rows = static_cast<int>(std::min<int64_t>(4, M - i0));
      const float* ar[4];
      for (int i = 0; i < 4; ++i) ar[i] = A + (i0 + std::min(i, rows - 1)) * lda + p0;
      for (int64_t j0 = 0; j0 < N; j0 += 4) {
        const int cols = static_cast<int>(std::min<int64_t>(4, N - j0));
        const float* br[4];
        for (int j = 0; j < 4; ++j) br[j] = B + (j0 + std::min(j, cols - 1)) * ldb + p0;
        tile4x4(ar, br, len, c + i0 * ldc + j0, ldc, rows, cols);
      }
    }
  }
}

}  // namespace

void fill_gemm_dot_avx512(GemmUkernel& uk) { uk.dot = &gemm_dot_avx512; }

}  // namespace kg::kernels_detail

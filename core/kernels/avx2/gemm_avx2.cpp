// AVX2+FMA SGEMM micro-kernel: 6 x 16 (12 ymm accumulators, 2 B vectors, 1 broadcast of the 16 registers).
#include <immintrin.h>

#include <cstdint>

#include "core/kernels/kernel_abi.h"

namespace kg::kernels_detail {
namespace {

template <int MR, int NV>
void sgemm_ukernel_avx2(int64_t kc, const float* __restrict a, const float* __restrict b, float* __restrict c,
                        int64_t ldc, float alpha, float beta) {
  __m256 acc[MR][NV];
#pragma GCC unroll 16
  for (int i = 0; i < MR; ++i)
#pragma GCC unroll 4
    for (int j = 0; j < NV; ++j) acc[i][j] = _mm256_setzero_ps();
  for (int64_t p = 0; p < kc; ++p) {
    __m256 bv[NV];
#pragma GCC unroll 4
    for (int j = 0; j < NV; ++j) bv[j] = _mm256_load_ps(b + j * 8);
#pragma GCC unroll 16
    for (int i = 0; i < MR; ++i) {
      const __m256 av = _mm256_broadcast_ss(a + i);
#pragma GCC unroll 4
      for (int j = 0; j < NV; ++j) acc[i][j] = _mm256_fmadd_ps(av, bv[j], acc[i][j]);
    }
    a += MR;
    b += NV * 8;
  }
  const __m256 va = _mm256_set1_ps(alpha);
  if (beta == 0.f) {
#pragma GCC unroll 16
    for (int i = 0; i < MR; ++i)
#pragma GCC unroll 4
      for (int j = 0; j < NV; ++j) _mm256_storeu_ps(c + i * ldc + j * 8, _mm256_mul_ps(va, acc[i][j]));
  } else {
    const __m256 vb = _mm256_set1_ps(beta);
#pragma GCC unroll 16
    for (int i = 0; i < MR; ++i)
#pragma GCC unroll 4
      for (int j = 0; j < NV; ++j) {
        float* cp = c + i * ldc + j * 8;
        _mm256_storeu_ps(cp, _mm256_fmadd_ps(va, acc[i][j], _mm256_mul_ps(vb, _mm256_loadu_ps(cp))));
      }
  }
}

template <int MR, int NV>
void sgemm_ukernel_indirect_avx2(int64_t kc, const float* __restrict a, const float* __restrict b,
                                 const int64_t* __restrict b_off, float* __restrict c, int64_t ldc,
                                 const float* __restrict bias, bool accumulate) {
  __m256 acc[MR][NV];
#pragma GCC unroll 16
  for (int i = 0; i < MR; ++i) {
    const __m256 init = bias ? _mm256_set1_ps(bias[i]) : _mm256_setzero_ps();
#pragma GCC unroll 4
    for (int j = 0; j < NV; ++j) acc[i][j] = init;
  }
  for (int64_t p = 0; p < kc; ++p) {
    const float* bp = b + b_off[p];
    __m256 bv[NV];
#pragma GCC unroll 4
    for (int j = 0; j < NV; ++j) bv[j] = _mm256_loadu_ps(bp + j * 8);
#pragma GCC unroll 16
    for (int i = 0; i < MR; ++i) {
      const __m256 av = _mm256_broadcast_ss(a + i);
#pragma GCC unroll 4
      for (int j = 0; j < NV; ++j) acc[i][j] = _mm256_fmadd_ps(av, bv[j], acc[i][j]);
    }
    a += MR;
  }
#pragma GCC unroll 16
  for (int i = 0; i < MR; ++i)
#pragma GCC unroll 4
    for (int j = 0; j < NV; ++j) {
      float* cp = c + i * ldc + j * 8;
      _mm256_storeu_ps(cp, accumulate ? _mm256_add_ps(acc[i][j], _mm256_loadu_ps(cp)) : acc[i][j]);
    }
}

}  // namespace

void fill_gemm_avx2(GemmUkernel& uk) {
  uk.mr = 6;
  uk.nr = 16;
  uk.mc = 6 * 32;
  uk.kc = 256;
  uk.nc = 16 * 64;
  uk.fn = &sgemm_ukernel_avx2<6, 2>;
  uk.fn_indirect = &sgemm_ukernel_indirect_avx2<6, 2>;
}

}  // namespace kg::kernels_detail

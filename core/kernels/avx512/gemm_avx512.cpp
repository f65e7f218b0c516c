// AVX-512 SGEMM micro-kernels: MR rows x (16*NV) columns of C held in MR*NV zmm accumulators; each depth step
// loads NV vectors of packed B and broadcasts MR scalars of packed A (embedded-broadcast FMAs).
// GCC 12 warns about the deliberately undefined source vectors inside its own AVX-512 intrinsics.
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <immintrin.h>

#include <cstdint>
#include <utility>

#include "core/kernels/kernel_abi.h"

namespace kg::kernels_detail {
namespace {

#include "core/kernels/avx512/sgemm_tile_avx512.inc"

template <int MR, int NV, int AS = MR>
void sgemm_ukernel_indirect_avx512(int64_t kc, const float* __restrict a, const float* __restrict b,
                                   const int64_t* __restrict b_off, float* __restrict c, int64_t ldc,
                                   const float* __restrict bias, bool accumulate) {
  __m512 acc[MR][NV];
#pragma GCC unroll 32
  for (int i = 0; i < MR; ++i) {
    const __m512 init = bias ? _mm512_set1_ps(bias[i]) : _mm512_setzero_ps();
#pragma GCC unroll 8
    for (int j = 0; j < NV; ++j) {
      _mm_prefetch(reinterpret_cast<const char*>(c + i * ldc + j * 16), _MM_HINT_T0);
      acc[i][j] = init;
    }
  }
  asm volatile("" : "+r"(c));
  const auto step = [&](int u) __attribute__((always_inline)) {
    const float* bp = b + b_off[u];
    // The B rows sit at unrelated offsets; fetch the row kIndirectReadAhead steps ahead (its 128 unaligned
    // bytes span up to 3 lines). Callers pad b_off (kernel_abi.h). Faster at any distance of 8 to 32
    // (docs/kernels.md, "Figures behind the kernel constants").
    const char* pf = reinterpret_cast<const char*>(b + b_off[u + kIndirectReadAhead]);
    _mm_prefetch(pf, _MM_HINT_T0);
    _mm_prefetch(pf + 64, _MM_HINT_T0);
    _mm_prefetch(pf + 127, _MM_HINT_T0);
    __m512 bv[NV];
#pragma GCC unroll 8
    for (int j = 0; j < NV; ++j) bv[j] = _mm512_loadu_ps(bp + j * 16);
#pragma GCC unroll 32
    for (int i = 0; i < MR; ++i) {
      const __m512 av = _mm512_set1_ps(a[u * AS + i]);
#pragma GCC unroll 8
      for (int j = 0; j < NV; ++j) acc[i][j] = _mm512_fmadd_ps(av, bv[j], acc[i][j]);
    }
  };
  // Two steps an iteration, as in sgemm_ukernel_avx512.
  int64_t p = 0;
  for (; p + 2 <= kc; p += 2) {
    step(0);
    step(1);
    a += 2 * AS;
    b_off += 2;
  }
  if (p < kc) step(0);
  asm volatile("" : "+r"(c));
#pragma GCC unroll 32
  for (int i = 0; i < MR; ++i)
#pragma GCC unroll 8
    for (int j = 0; j < NV; ++j) {
      float* cp = c + i * ldc + j * 16;
      _mm512_storeu_ps(cp, accumulate ? _mm512_add_ps(acc[i][j], _mm512_loadu_ps(cp)) : acc[i][j]);
    }
}

// Conv backward weight (conv.cpp, conv2d_backward_weight_rows): MR rows of gw^T read in place from the padded
// image through MR pointers (one broadcast each per depth step, no im2col packing), NV groups of 16 output
// channels of gy^T packed b_group floats apart. Two depth steps an iteration, as above.
template <int MR, int NV>
void conv_rows_ukernel_avx512(int64_t kc, const float* const* rows, const float* __restrict b,
                              int64_t b_group, float* __restrict c, int64_t ldc) {
  __m512 acc[MR][NV];
  const float* r[MR];
#pragma GCC unroll 16
  for (int i = 0; i < MR; ++i) {
    r[i] = rows[i];
#pragma GCC unroll 4
    for (int j = 0; j < NV; ++j) acc[i][j] = _mm512_setzero_ps();
  }
  const auto step = [&](int64_t p) __attribute__((always_inline)) {
    __m512 bv[NV];
#pragma GCC unroll 4
    for (int j = 0; j < NV; ++j) bv[j] = _mm512_load_ps(b + j * b_group + p * 16);
#pragma GCC unroll 16
    for (int i = 0; i < MR; ++i) {
      const __m512 av = _mm512_set1_ps(r[i][p]);
#pragma GCC unroll 4
      for (int j = 0; j < NV; ++j) acc[i][j] = _mm512_fmadd_ps(av, bv[j], acc[i][j]);
    }
  };
  int64_t p = 0;
  for (; p + 2 <= kc; p += 2) {
    step(p);
    step(p + 1);
  }
  if (p < kc) step(p);
#pragma GCC unroll 16
  for (int i = 0; i < MR; ++i)
#pragma GCC unroll 4
    for (int j = 0; j < NV; ++j) {
      float* cp = c + i * ldc + j * 16;
      _mm512_storeu_ps(cp, _mm512_add_ps(acc[i][j], _mm512_loadu_ps(cp)));
    }
}

// Row-count variants of the 14 x 32 tile: entry r computes r rows from 14-wide A panels.
template <int... R>
void fill_rows(GemmUkernel& uk, std::integer_sequence<int, R...>) {
  ((uk.fn_rows[R + 1] = &sgemm_ukernel_avx512<R + 1, 2, 14>), ...);
  ((uk.fn_indirect_rows[R + 1] = &sgemm_ukernel_indirect_avx512<R + 1, 2, 14>), ...);
}

}  // namespace

void fill_gemm_avx512(GemmUkernel& uk) {
  // 14 x 32: 28 accumulators + 2 B vectors + 1 broadcast of the 32 zmm registers (measured: docs/kernels.md).
  uk.mr = 14;
  uk.nr = 32;
  uk.mc = 14 * 24;
  uk.kc = 384;
  uk.nc = 32 * 20;
  uk.fn = &sgemm_ukernel_avx512<14, 2>;
  uk.fn_indirect = &sgemm_ukernel_indirect_avx512<14, 2>;
  fill_rows(uk, std::make_integer_sequence<int, 14>());
  // Rows x columns by the number of output channels (a 64 x 64 / 16 x 16 / 32 x 32 3x3 backward weight,
  // in-process against other tiles: 6 x 64 beat 9 x 32 and 8 x 48; 12 x 16 beat 18 x 16, which spills its row
  // pointers).
}

void fill_conv_rows_avx512(ConvUkernels& ck) {
  ck.rows[0] = {12, &conv_rows_ukernel_avx512<12, 1>};
  ck.rows[1] = {12, &conv_rows_ukernel_avx512<12, 2>};
  ck.rows[2] = {6, &conv_rows_ukernel_avx512<6, 4>};
}

}  // namespace kg::kernels_detail

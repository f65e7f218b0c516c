// AVX-512 SGEMM micro-kernels: MR rows x (16*NV) columns of C held in MR*NV zmm accumulators; each depth step
// loads NV vectors of packed B and broadcasts MR scalars of packed A (embedded-broadcast FMAs).
// GCC 12 warns about the deliberately undefined source vectors inside its own AVX-512 intrinsics.
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <immintrin.h>

#include <cstdint>
#include <utility>

#include "core/kernels/isa_fill.h"

namespace kg::kernels_detail {
namespace {

// How many depth steps before the end of the micro-kernel's loop the C tile is requested (about 900 cycles of
// the 14 x 32 tile: an L3 hit's latency several times over).
constexpr int64_t kCPrefetchSteps = 64;

// R rows of C (R <= MR) from A panels packed MR wide (AS = MR): the full tile is R = MR; smaller R serve the last,
// partial row block without computing (or copying) padding rows.
template <int MR, int NV, int AS = MR, int STEPS = 2>
void sgemm_ukernel_avx512(int64_t kc, const float* __restrict a, const float* __restrict b, float* __restrict c,
                          int64_t ldc, float alpha, float beta) {
  __m512 acc[MR][NV];
#pragma GCC unroll 32
  for (int i = 0; i < MR; ++i)
#pragma GCC unroll 8
    for (int j = 0; j < NV; ++j) acc[i][j] = _mm512_setzero_ps();
  // One depth step u of the current pair: B row u, A column u.
  const auto step = [&](int u) __attribute__((always_inline)) {
    __m512 bv[NV];
#pragma GCC unroll 8
    for (int j = 0; j < NV; ++j) bv[j] = _mm512_load_ps(b + u * NV * 16 + j * 16);
#pragma GCC unroll 32
    for (int i = 0; i < MR; ++i) {
      const __m512 av = _mm512_set1_ps(a[u * AS + i]);
#pragma GCC unroll 8
      for (int j = 0; j < NV; ++j) acc[i][j] = _mm512_fmadd_ps(av, bv[j], acc[i][j]);
    }
  };
  // STEPS (1 or 2) depth steps an iteration: the loop's own pointer and counter updates take issue slots on the
  // FMA ports; two steps took the 14 x 32 tile from ~85 % to ~90 % of the measured FMA peak (bm_ukernel against
  // bm_fma_peak, one thread; four steps were no better than one). The sums' order is the same either way.
  const auto steps_to = [&](int64_t& p, int64_t end) __attribute__((always_inline)) {
    for (; p + STEPS <= end; p += STEPS) {
      step(0);
      if constexpr (STEPS == 2) step(1);
      a += STEPS * AS;
      b += STEPS * NV * 16;
    }
  };
  // The C lines are requested kCPrefetchSteps depth steps before the end, not at the start: fetched into L1
  // at the start, they were evicted again by the B micro-panel streaming through it (kc x 128 bytes) before
  // the stores. Measured (2 threads, the driver's loops over packed operands at 2048^3, five alternating
  // pairs): 377 / 381 / 371 / 379 / 405 -> 390 / 390 / 391 / 396 / 406 GFLOP/s (mean of 8 calls).
  int64_t p = 0;
  steps_to(p, kc - kCPrefetchSteps);
  asm volatile("" : "+r"(c));
#pragma GCC unroll 32
  for (int i = 0; i < MR; ++i)
#pragma GCC unroll 8
    for (int j = 0; j < NV; ++j) _mm_prefetch(reinterpret_cast<const char*>(c + i * ldc + j * 16), _MM_HINT_T0);
  steps_to(p, kc);
  if (p < kc) step(0);
  // Make c opaque here so that GCC recomputes the row addresses instead of keeping them live through the depth
  // loop (it spilled a B vector to the stack for that at 12 x 32).
  asm volatile("" : "+r"(c));
  const __m512 va = _mm512_set1_ps(alpha);
  if (beta == 0.f) {
#pragma GCC unroll 32
    for (int i = 0; i < MR; ++i)
#pragma GCC unroll 8
      for (int j = 0; j < NV; ++j) _mm512_storeu_ps(c + i * ldc + j * 16, _mm512_mul_ps(va, acc[i][j]));
  } else {
    const __m512 vb = _mm512_set1_ps(beta);
#pragma GCC unroll 32
    for (int i = 0; i < MR; ++i)
#pragma GCC unroll 8
      for (int j = 0; j < NV; ++j) {
        float* cp = c + i * ldc + j * 16;
        _mm512_storeu_ps(cp, _mm512_fmadd_ps(va, acc[i][j], _mm512_mul_ps(vb, _mm512_loadu_ps(cp))));
      }
  }
}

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
    // The B rows sit at unrelated offsets; fetch the row kIndirectReadAhead steps ahead (its 128 unaligned bytes
    // span up to 3 lines). Callers pad b_off (isa_fill.h). Measured: 64->64 3x3 at
    // 240x320, one thread, 38.0 -> 35.6 ms (distance 8, 16, 32 alike).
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
void conv_rows_ukernel_avx512(int64_t kc, const float* const* rows, const float* __restrict b, int64_t b_group,
                              float* __restrict c, int64_t ldc) {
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

bool gemm_ukernel_candidate_avx512(int index, GemmUkernel& uk) {
  // Alternatives kept for the micro-kernel benchmark (bench_gemm.cpp, bm_ukernel). Only the tile, its blocking
  // and the micro-kernel change; everything else of `uk` is kept, its row-count and indirect variants only for
  // the same tile.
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
  // Rows x columns by the number of output channels (a 64 x 64 / 16 x 16 / 32 x 32 3x3 backward weight, in-process
  // against other tiles: 6 x 64 beat 9 x 32 and 8 x 48; 12 x 16 beat 18 x 16, which spills its row pointers).
  uk.conv_rows[0] = {12, &conv_rows_ukernel_avx512<12, 1>};
  uk.conv_rows[1] = {12, &conv_rows_ukernel_avx512<12, 2>};
  uk.conv_rows[2] = {6, &conv_rows_ukernel_avx512<6, 4>};
}

}  // namespace kg::kernels_detail

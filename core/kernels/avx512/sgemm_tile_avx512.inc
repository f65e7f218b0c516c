// The AVX-512 SGEMM micro-kernel template (see gemm_avx512.cpp), shared by the kernel table's tile
// (gemm_avx512.cpp) and the alternative tiles the micro-kernel benchmark compares it with
// (tests/kernel_candidates). Include inside an anonymous namespace of a file compiled with AVX-512 flags, after
// <immintrin.h>, <cstdint> and core/kernels/kernel_abi.h.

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
  // the stores (docs/kernels.md, "Figures behind the kernel constants").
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


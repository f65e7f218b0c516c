// The blocked SGEMM driver (see gemm.h): packing of plain matrices, cache blocking, threading over the
// whole machine, edge tiles, and the scalar micro-kernel. Compiled without ISA flags.
#include "core/kernels/gemm.h"

#include <algorithm>
#include <mutex>

#include "core/check.h"
#include "core/kernels/workspace.h"
#include "core/parallel.h"

namespace kg::kernels_detail {
namespace {

int64_t round_up(int64_t x, int64_t m) { return (x + m - 1) / m * m; }

// sgemm's dot-product path (set_gemm_dot_enabled) and where it applies: C = A * B^T with M * N <= kDotMaxC and
// K >= kDotMinK (measured: docs/kernels.md, section 3).
bool g_dot_enabled = true;
constexpr int64_t kDotMaxC = 1024, kDotMinK = 1024;

// Scalar micro-kernel, 4 x 8: small enough for the compiler to keep the tile in SSE registers.
constexpr int kScalarMr = 4, kScalarNr = 8;
void sgemm_ukernel_4x8_scalar(int64_t kc, const float* a, const float* b, float* c, int64_t ldc, float alpha,
                              float beta) {
  float acc[kScalarMr][kScalarNr] = {};
  for (int64_t p = 0; p < kc; ++p) {
    for (int i = 0; i < kScalarMr; ++i) {
      const float ai = a[p * kScalarMr + i];
      for (int j = 0; j < kScalarNr; ++j) acc[i][j] += ai * b[p * kScalarNr + j];
    }
  }
  for (int i = 0; i < kScalarMr; ++i)
    for (int j = 0; j < kScalarNr; ++j) {
      float& ci = c[i * ldc + j];
      ci = beta == 0.f ? alpha * acc[i][j] : alpha * acc[i][j] + beta * ci;
    }
}

void sgemm_ukernel_indirect_4x8_scalar(int64_t kc, const float* a, const float* b, const int64_t* b_off, float* c,
                                       int64_t ldc, const float* bias, bool accumulate) {
  float acc[kScalarMr][kScalarNr];
  for (int i = 0; i < kScalarMr; ++i)
    for (int j = 0; j < kScalarNr; ++j) acc[i][j] = bias ? bias[i] : 0.f;
  for (int64_t p = 0; p < kc; ++p) {
    const float* bp = b + b_off[p];
    for (int i = 0; i < kScalarMr; ++i) {
      const float ai = a[p * kScalarMr + i];
      for (int j = 0; j < kScalarNr; ++j) acc[i][j] += ai * bp[j];
    }
  }
  for (int i = 0; i < kScalarMr; ++i)
    for (int j = 0; j < kScalarNr; ++j) c[i * ldc + j] = accumulate ? c[i * ldc + j] + acc[i][j] : acc[i][j];
}

struct UkernelRegistry {
  GemmUkernel uk[3];
  bool present[3] = {false, false, false};
  UkernelRegistry() {
    uk[0].mr = kScalarMr;
    uk[0].nr = kScalarNr;
    uk[0].mc = 128;
    uk[0].kc = 256;
    uk[0].nc = 1024;
    uk[0].fn = &sgemm_ukernel_4x8_scalar;
    uk[0].fn_indirect = &sgemm_ukernel_indirect_4x8_scalar;
    fill_pack_scalar(uk[0]);
    present[0] = true;
    // Fill only what this CPU runs (the fill functions are compiled with ISA flags).
#ifdef KG_HAVE_AVX2_KERNELS
    if (isa_supported(Isa::avx2)) {
      fill_gemm_avx2(uk[1]);
      fill_pack_avx2(uk[1]);
      present[1] = true;
    }
#endif
#ifdef KG_HAVE_AVX512_KERNELS
    if (isa_supported(Isa::avx512)) {
      fill_gemm_avx512(uk[2]);
      fill_pack_avx512(uk[2]);
      fill_gemm_dot_avx512(uk[2]);
      present[2] = true;
    }
#endif
  }
};
UkernelRegistry& registry() {
  static UkernelRegistry r;
  return r;
}

// One thread's share: rows [i_begin, i_end) x columns [j_begin, j_end) of C, all of K.
void gemm_serial(const GemmUkernel& uk, int64_t i_begin, int64_t i_end, int64_t j_begin, int64_t j_end, int64_t K,
                 float alpha, const GemmASource& a, const GemmBSource& b, float beta, float* C, int64_t ldc) {
  const int MR = uk.mr, NR = uk.nr;
  const int64_t KC = std::min<int64_t>(uk.kc, K);
  const int64_t MC = std::min<int64_t>(uk.mc, round_up(i_end - i_begin, MR));
  const int64_t NC = std::min<int64_t>(uk.nc, round_up(j_end - j_begin, NR));
  float* pa = workspace(WorkspaceSlot::gemm_a, static_cast<size_t>(MC * KC));
  float* pb = workspace(WorkspaceSlot::gemm_b, static_cast<size_t>(NC * KC));
  alignas(64) float tmp[32 * 64];  // edge tile; every micro-kernel has mr * nr <= 2048
  for (int64_t jc = j_begin; jc < j_end; jc += NC) {
    const int64_t nc = std::min(NC, j_end - jc);
    for (int64_t pc = 0; pc < K; pc += KC) {
      const int64_t kc = std::min(KC, K - pc);
      const float beta_eff = pc == 0 ? beta : 1.f;
      b.pack(pb, pc, kc, jc, nc, NR);
      for (int64_t ic = i_begin; ic < i_end; ic += MC) {
        const int64_t mc = std::min(MC, i_end - ic);
        a.pack(pa, ic, mc, pc, kc, MR);
        for (int64_t ir = 0; ir < mc; ir += MR) {
          const int64_t mr = std::min<int64_t>(MR, mc - ir);
          const float* ap = pa + ir * kc;
          for (int64_t jr = 0; jr < nc; jr += NR) {
            const int64_t nr = std::min<int64_t>(NR, nc - jr);
            const float* bp = pb + jr * kc;
            float* c = C + (ic + ir) * ldc + jc + jr;
            if (nr == NR && (mr == MR || uk.fn_rows[mr])) {
              (mr == MR ? uk.fn : uk.fn_rows[mr])(kc, ap, bp, c, ldc, alpha, beta_eff);
              continue;
            }
            uk.fn(kc, ap, bp, tmp, NR, 1.f, 0.f);
            for (int64_t i = 0; i < mr; ++i)
              for (int64_t j = 0; j < nr; ++j) {
                float& ci = c[i * ldc + j];
                ci = beta_eff == 0.f ? alpha * tmp[i * NR + j] : alpha * tmp[i * NR + j] + beta_eff * ci;
              }
          }
        }
      }
    }
  }
}

}  // namespace

void MatrixASource::pack(float* dst, int64_t i0, int64_t mc, int64_t p0, int64_t kc, int mr) const {
  fn_(dst, a_, lda_, trans_, i0, mc, p0, kc, mr);
}
void MatrixBSource::pack(float* dst, int64_t p0, int64_t kc, int64_t j0, int64_t nc, int nr) const {
  fn_(dst, b_, ldb_, trans_, p0, kc, j0, nc, nr);
}

void gemm_driver(const GemmUkernel& uk, int64_t M, int64_t N, int64_t K, float alpha, const GemmASource& a,
                 const GemmBSource& b, float beta, float* C, int64_t ldc, bool threaded) {
  if (M <= 0 || N <= 0) return;
  if (K <= 0 || alpha == 0.f) {
    for (int64_t i = 0; i < M; ++i)
      for (int64_t j = 0; j < N; ++j) C[i * ldc + j] = beta == 0.f ? 0.f : beta * C[i * ldc + j];
    return;
  }
  const int threads = threaded && !in_parallel_region() ? num_threads() : 1;
  const double work = static_cast<double>(M) * N * K;
  if (threads <= 1 || work < 64.0 * 64 * 64) {
    gemm_serial(uk, 0, M, 0, N, K, alpha, a, b, beta, C, ldc);
    return;
  }
  // Split the wider of M and N into one contiguous range per thread, aligned to the tile, so each thread
  // packs its own operand blocks and no synchronisation is needed inside the blocked loops.
  const bool split_n = N >= M || (M + uk.mr - 1) / uk.mr < threads;
  const int64_t extent = split_n ? N : M;
  const int64_t tile = split_n ? uk.nr : uk.mr;
  const int64_t chunk = round_up((extent + threads - 1) / threads, tile);
  const int64_t parts = (extent + chunk - 1) / chunk;
  parallel_for(0, parts, 1, [&](int64_t t0, int64_t t1) {
    for (int64_t t = t0; t < t1; ++t) {
      const int64_t lo = t * chunk, hi = std::min(extent, lo + chunk);
      if (split_n)
        gemm_serial(uk, 0, M, lo, hi, K, alpha, a, b, beta, C, ldc);
      else
        gemm_serial(uk, lo, hi, 0, N, K, alpha, a, b, beta, C, ldc);
    }
  });
}

const GemmUkernel& gemm_ukernel(Isa isa) {
  UkernelRegistry& r = registry();
  const int i = static_cast<int>(isa);
  KG_CHECK(i >= 0 && i < 3 && r.present[i], "gemm_ukernel: this build has no ", isa_name(isa), " micro-kernel");
  return r.uk[i];
}

bool set_gemm_ukernel_candidate_avx512(int index) {
#ifdef KG_HAVE_AVX512_KERNELS
  if (!isa_supported(Isa::avx512)) return false;
  GemmUkernel& uk = registry().uk[2];
  return gemm_ukernel_candidate_avx512(index, uk);
#else
  (void)index;
  return false;
#endif
}

void set_gemm_dot_enabled(bool enabled) { g_dot_enabled = enabled; }

void set_gemm_blocking(Isa isa, int64_t mc, int64_t kc, int64_t nc) {
  GemmUkernel& uk = const_cast<GemmUkernel&>(gemm_ukernel(isa));
  KG_CHECK(mc >= uk.mr && mc % uk.mr == 0 && nc >= uk.nr && nc % uk.nr == 0 && kc >= 1,
           "set_gemm_blocking: mc must be a multiple of ", uk.mr, ", nc of ", uk.nr, ", kc >= 1; got mc=", mc,
           " kc=", kc, " nc=", nc);
  uk.mc = mc;
  uk.kc = kc;
  uk.nc = nc;
}

namespace {

// C = alpha * A * B^T + beta * C on the dot kernel. Depth parts of a fixed length (not one per thread), summed
// in order, so the result does not depend on the thread count; threads take (part, 4-row block) items.
constexpr int64_t kDotPart = 4096;
void gemm_dot(const GemmUkernel& uk, int64_t M, int64_t N, int64_t K, float alpha, const float* A, int64_t lda,
              const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  const int64_t parts = (K + kDotPart - 1) / kDotPart, row_blocks = (M + 3) / 4, mn = M * N;
  // The partial sums (at most parts * kDotMaxC floats) in the calling thread's packing workspace: the dot
  // kernel packs nothing, and the threads only write their own (part, row block) rows of it.
  float* acc = workspace(WorkspaceSlot::gemm_a, static_cast<size_t>(parts * mn));
  std::fill(acc, acc + parts * mn, 0.f);
  parallel_for(0, parts * row_blocks, 1, [&](int64_t q0, int64_t q1) {
    for (int64_t q = q0; q < q1; ++q) {
      const int64_t part = q / row_blocks, i0 = (q % row_blocks) * 4, p0 = part * kDotPart;
      uk.dot(std::min<int64_t>(4, M - i0), N, std::min(kDotPart, K - p0), A + i0 * lda + p0, lda, B + p0, ldb,
             acc + part * mn + i0 * N, N);
    }
  });
  for (int64_t part = 1; part < parts; ++part)
    for (int64_t e = 0; e < mn; ++e) acc[e] += acc[part * mn + e];
  for (int64_t i = 0; i < M; ++i)
    for (int64_t j = 0; j < N; ++j) {
      float& c = C[i * ldc + j];
      const float v = alpha * acc[i * N + j];
      c = beta == 0.f ? v : v + beta * c;
    }
}

// The dot kernel wins where C is small and the depth long: the packed GEMM's 14 x 32 tile is then mostly
// padding and every packed element is used by few FMAs. Measured: docs/benchmarks.md (2026-12-21).
bool use_dot(const GemmUkernel& uk, bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K) {
  return uk.dot && g_dot_enabled && !trans_a && trans_b && M * N <= kDotMaxC && K >= kDotMinK;
}

void sgemm_with(Isa isa, bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
                int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  const GemmUkernel& uk = gemm_ukernel(isa);
  if (M > 0 && N > 0 && alpha != 0.f && use_dot(uk, trans_a, trans_b, M, N, K)) {
    gemm_dot(uk, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
    return;
  }
  const MatrixASource as(A, lda, trans_a, uk.pack_a);
  const MatrixBSource bs(B, ldb, trans_b, uk.pack_b);
  gemm_driver(uk, M, N, K, alpha, as, bs, beta, C, ldc, true);
}
}  // namespace

void sgemm_scalar(bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
                  int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  sgemm_with(Isa::scalar, trans_a, trans_b, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
}
void sgemm_avx2(bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
                int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  sgemm_with(Isa::avx2, trans_a, trans_b, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
}
void sgemm_avx512(bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
                  int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  sgemm_with(Isa::avx512, trans_a, trans_b, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
}

}  // namespace kg::kernels_detail

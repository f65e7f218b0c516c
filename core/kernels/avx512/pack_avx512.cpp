// avx512 GEMM packing (plain matrices, both transposes, and implicit im2col): simd_pack.inc on avx512
// primitives. GCC 12 warns about the deliberately undefined source vectors inside its own AVX-512 intrinsics.
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <immintrin.h>

#include <cstdint>

#include "core/kernels/kernel_abi.h"

namespace kg::kernels_detail {
namespace {

#include "core/kernels/avx512/simd_prims_avx512.inc"
#include "core/kernels/simd_pack.inc"

// In-register transpose of 16 rows of 16 floats: on return r[q] holds column q (lane i = old r[i][q]).
__attribute__((always_inline)) inline void transpose16(__m512 r[16]) {
  __m512 t[16], u[16];
  // Every loop here and over r[] in the callers is unrolled in full: rolled, GCC -O2 keeps the arrays on the
  // stack (pack_a at lda 1024 ran at 4.3 elements/ns rolled, 8.1 unrolled; /tmp harness, one thread).
#pragma GCC unroll 16
  for (int i = 0; i < 16; i += 2) {
    t[i] = _mm512_unpacklo_ps(r[i], r[i + 1]);
    t[i + 1] = _mm512_unpackhi_ps(r[i], r[i + 1]);
  }
  // Per 128-bit lane L, u[g + k] holds column 4L + k of rows g..g+3.
#pragma GCC unroll 16
  for (int g = 0; g < 16; g += 4) {
    u[g + 0] = _mm512_shuffle_ps(t[g + 0], t[g + 2], _MM_SHUFFLE(1, 0, 1, 0));
    u[g + 1] = _mm512_shuffle_ps(t[g + 0], t[g + 2], _MM_SHUFFLE(3, 2, 3, 2));
    u[g + 2] = _mm512_shuffle_ps(t[g + 1], t[g + 3], _MM_SHUFFLE(1, 0, 1, 0));
    u[g + 3] = _mm512_shuffle_ps(t[g + 1], t[g + 3], _MM_SHUFFLE(3, 2, 3, 2));
  }
#pragma GCC unroll 16
  for (int k = 0; k < 4; ++k) {
    const __m512 v_lo = _mm512_shuffle_f32x4(u[k], u[4 + k], _MM_SHUFFLE(2, 0, 2, 0));
    const __m512 v_hi = _mm512_shuffle_f32x4(u[k], u[4 + k], _MM_SHUFFLE(3, 1, 3, 1));
    const __m512 w_lo = _mm512_shuffle_f32x4(u[8 + k], u[12 + k], _MM_SHUFFLE(2, 0, 2, 0));
    const __m512 w_hi = _mm512_shuffle_f32x4(u[8 + k], u[12 + k], _MM_SHUFFLE(3, 1, 3, 1));
    r[k] = _mm512_shuffle_f32x4(v_lo, w_lo, _MM_SHUFFLE(2, 0, 2, 0));
    r[8 + k] = _mm512_shuffle_f32x4(v_lo, w_lo, _MM_SHUFFLE(3, 1, 3, 1));
    r[4 + k] = _mm512_shuffle_f32x4(v_hi, w_hi, _MM_SHUFFLE(2, 0, 2, 0));
    r[12 + k] = _mm512_shuffle_f32x4(v_hi, w_hi, _MM_SHUFFLE(3, 1, 3, 1));
  }
}

// Up to 16 rows (src, src + ld, ...; `rows` of them real, the rest zero) at depth [0, kc) into a packed panel
// whose depth steps are `stride` floats apart: 16 depth steps of the 16 rows are loaded as rows and
// transposed in registers, instead of one strided gather per depth step (about 3x faster at ld = 1024-76800);
// each store is masked to the panel's first lanes (store_mask) and also writes its zero padding. ROWS > 0:
// rows == ROWS, a constant, so that the loads unroll without branches and the 16 rows stay in registers (4.2
// -> 8 elements/ns for the 14-row A panels at lda 1024, one thread).
template <int ROWS>
void pack_rows16(float* d, const float* src, int64_t ld, int64_t kc, int64_t stride, __mmask16 store_mask,
                 int64_t rows) {
  for (int64_t p = 0; p < kc; p += 16) {
    const int64_t cnt = kc - p < 16 ? kc - p : 16;
    const __mmask16 load_mask = vtail_mask(cnt);
    __m512 r[16];
#pragma GCC unroll 16
    for (int i = 0; i < 16; ++i) {
      if constexpr (ROWS > 0)
        r[i] = i < ROWS ? _mm512_maskz_loadu_ps(load_mask, src + i * ld + p) : _mm512_setzero_ps();
      else
        r[i] = i < rows ? _mm512_maskz_loadu_ps(load_mask, src + i * ld + p) : _mm512_setzero_ps();
    }
    transpose16(r);
    if (cnt == 16) {
#pragma GCC unroll 16
      for (int q = 0; q < 16; ++q) _mm512_mask_storeu_ps(d + (p + q) * stride, store_mask, r[q]);
    } else {
      for (int64_t q = 0; q < cnt; ++q) _mm512_mask_storeu_ps(d + (p + q) * stride, store_mask, r[q]);
    }
  }
}

// Row-major A (not transposed) into mr-wide panels, a panel at a time (the full 14-row panels of the AVX-512
// tile on the constant-size path).
void pack_a_avx512(float* dst, const float* a, int64_t lda, bool trans, int64_t i0, int64_t mc, int64_t p0,
                   int64_t kc, int mr) {
  if (trans || mr > 16) {
    pack_a_impl(dst, a, lda, trans, i0, mc, p0, kc, mr);
    return;
  }
  const __mmask16 store_mask = vtail_mask(mr);
  for (int64_t r0 = 0; r0 < mc; r0 += mr) {
    const int64_t rows = mc - r0 < mr ? mc - r0 : mr;
    const float* src = a + (i0 + r0) * lda + p0;
    if (mr == 14 && rows == 14)
      pack_rows16<14>(dst + r0 * kc, src, lda, kc, mr, store_mask, rows);
    else
      pack_rows16<0>(dst + r0 * kc, src, lda, kc, mr, store_mask, rows);
  }
}

// B packed for sgemm: transposed B (the N x K weights of a linear layer, x W^T) 16 columns (rows of B) at a
// time through pack_rows16 instead of one strided gather per depth step in pack_b_impl; plain B as
// pack_b_impl: 10-25 % faster nt products (docs/kernels.md, "Figures behind the kernel constants").
void pack_b_avx512(float* dst, const float* b, int64_t ldb, bool trans, int64_t p0, int64_t kc, int64_t j0,
                   int64_t nc, int nr) {
  if (!trans || nr % 16 != 0) {
    pack_b_impl(dst, b, ldb, trans, p0, kc, j0, nc, nr);
    return;
  }
  for (int64_t r0 = 0; r0 < nc; r0 += nr) {
    const int64_t cols = nc - r0 < nr ? nc - r0 : nr;
    for (int64_t g = 0; g < nr; g += 16) {
      const int64_t gc = cols - g <= 0 ? 0 : (cols - g < 16 ? cols - g : 16);
      float* d = dst + r0 * kc + g;
      const float* src = b + (j0 + r0 + (gc > 0 ? g : 0)) * ldb + p0;
      if (gc == 16)
        pack_rows16<16>(d, src, ldb, kc, nr, 0xFFFF, gc);
      else
        pack_rows16<0>(d, src, ldb, kc, nr, 0xFFFF, gc);
    }
  }
}

// A' of conv backward input: per output channel o, the mr x kk block of w (rows c, taps t; contiguous) is
// loaded as rows, transposed in registers, and its columns stored in reverse tap order, instead of mr strided
// scalar loads per depth step (the scalar version took 2.7 % of the 120x160 RGB branch's forward + backward).
void pack_a_flipped_avx512(float* dst, const float* w, int64_t rows_total, int64_t kk, int64_t i0, int64_t mc,
                           int64_t p0, int64_t kc, int mr) {
  if (kk > 16 || mr > 16) {
    pack_a_flipped_impl(dst, w, rows_total, kk, i0, mc, p0, kc, mr);
    return;
  }
  const __mmask16 store_mask = vtail_mask(mr), load_mask = vtail_mask(kk);
  for (int64_t r0 = 0; r0 < mc; r0 += mr) {
    const int64_t rows = mc - r0 < mr ? mc - r0 : mr;
    float* d = dst + r0 * kc;
    // Depth steps [p, p + n) of channel o: taps [t, t + n).
    for (int64_t p = 0; p < kc;) {
      const int64_t o = (p0 + p) / kk, t = p0 + p - o * kk, n = kk - t < kc - p ? kk - t : kc - p;
      const float* src = w + (o * rows_total + i0 + r0) * kk;
      prefetch_flipped_block(src, rows_total, kk, rows);
      __m512 r[16];
#pragma GCC unroll 16
      for (int i = 0; i < 16; ++i)
        r[i] = i < rows ? _mm512_maskz_loadu_ps(load_mask, src + i * kk) : _mm512_setzero_ps();
      transpose16(r);
      // r[q] holds tap q of the rows (zero past `rows`: the panel's padding); depth step t + u takes tap
      // kk-1-t-u.
      for (int64_t u = 0; u < n; ++u) _mm512_mask_storeu_ps(d + (p + u) * mr, store_mask, r[kk - 1 - t - u]);
      p += n;
    }
  }
}

// op(B)(p, j) = x[row_base[p] + col_off[j]] (the transposed im2col matrix of conv backward weight). Where 16
// consecutive depth rows p are 16 consecutive floats of x (stride-1 pixels of one output row), 16 columns are
// read as 16 contiguous runs along p and transposed in registers; elsewhere one masked gather per depth row.
// Gathers touch 16 unrelated cache lines each and ran at ~2.3 elements/ns; this is several times faster.
void pack_gather_b_avx512(float* dst, const float* x, const int64_t* row_base, const int32_t* col_off,
                          int64_t p0, int64_t kc, int64_t j0, int64_t nc, int nr) {
  if (nr % 16 != 0) {
    pack_gather_b_impl(dst, x, row_base, col_off, p0, kc, j0, nc, nr);
    return;
  }
  const int64_t* rb = row_base + p0;
  for (int64_t r0 = 0; r0 < nc; r0 += nr) {
    const int64_t cols = nc - r0 < nr ? nc - r0 : nr;
    const int32_t* off = col_off + j0 + r0;
    float* d = dst + r0 * kc;
    for (int64_t p = 0; p < kc; p += 16) {
      const int64_t pcnt = kc - p < 16 ? kc - p : 16;
      const bool contiguous = pcnt == 16 && rb[p + 15] - rb[p] == 15;
      for (int64_t t = 0; t < nr; t += 16) {
        const int64_t tc = cols - t <= 0 ? 0 : (cols - t < 16 ? cols - t : 16);
        if (contiguous && tc == 16) {
          const float* base = x + rb[p];
          __m512 v[16];
#pragma GCC unroll 16
          for (int i = 0; i < 16; ++i) {
            // 4 blocks ahead along the row (docs/kernels.md, "Figures behind the kernel constants").
            _mm_prefetch(reinterpret_cast<const char*>(base + off[t + i] + 64), _MM_HINT_T0);
            v[i] = _mm512_loadu_ps(base + off[t + i]);
          }
          transpose16(v);
#pragma GCC unroll 16
          for (int q = 0; q < 16; ++q) _mm512_storeu_ps(d + (p + q) * nr + t, v[q]);
          continue;
        }
        // Masked-off lanes are zero, so the panel's zero padding is written too.
        for (int64_t q = 0; q < pcnt; ++q)
          _mm512_storeu_ps(d + (p + q) * nr + t,
                           tc == 0 ? _mm512_setzero_ps() : vgather_idx_n(x + rb[p + q], off + t, tc));
      }
    }
  }
}

}  // namespace

void fill_pack_avx512(GemmUkernel& uk) {
  fill_pack_fns(uk);
  uk.pack_a = &pack_a_avx512;
  uk.pack_b = &pack_b_avx512;
  uk.pack_a_flipped = &pack_a_flipped_avx512;
  uk.pack_gather_b = &pack_gather_b_avx512;
}

}  // namespace kg::kernels_detail

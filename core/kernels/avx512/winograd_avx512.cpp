// AVX-512 transforms of the Winograd F(2x2, 3x3) convolution (the driver is core/kernels/winograd.cpp): 16
// tiles of one tile row at a time, one tile per lane. The input side loads the patch rows straight from the
// image (masked loads give the zero padding), splits even and odd columns with two-source permutes and writes
// the 16 transformed values of each tile into the GEMM's packed B panels; the output side reads the 16 GEMM
// results of each tile and writes its 2 x 2 outputs interleaved back into rows of y.
#include <immintrin.h>

#include <algorithm>
#include <cstdint>

#include "core/kernels/kernel_abi.h"

namespace kg::kernels_detail {
namespace {

// Lanes k < n.
inline __mmask16 first_lanes(int64_t n) {
  return n >= 16 ? static_cast<__mmask16>(0xFFFF) : n <= 0 ? 0 : static_cast<__mmask16>((1u << n) - 1u);
}

// Lanes k < 16 with 0 <= ix + k < w: a load of row[ix ...] that reads nothing outside the row.
inline __mmask16 row_lanes(int64_t ix, int64_t w) {
  return static_cast<__mmask16>(first_lanes(w - ix) & ~first_lanes(-ix));
}

// row[ix + k] on the lanes of m, else 0. Integer address arithmetic: ix may be negative and the masked-off
// lanes are never read.
inline __m512 load_lanes(const float* row, int64_t ix, __mmask16 m) {
  const auto addr = reinterpret_cast<uintptr_t>(row) + static_cast<uintptr_t>(ix * 4);
  return _mm512_maskz_loadu_ps(m, reinterpret_cast<const float*>(addr));
}

// Calls fn(b, ty, tx0, tx1, q0) for each tile-row segment of the global tiles [t0, t1), q0 = the first tile's
// index relative to tbase.
template <class Fn>
inline void for_row_segments(const WinoGeom& g, int64_t t0, int64_t t1, int64_t tbase, Fn&& fn) {
  const int64_t per_image = g.TY * g.TX;
  for (int64_t t = t0; t < t1;) {
    const int64_t b = t / per_image, rem = t - b * per_image, ty = rem / g.TX, tx0 = rem - ty * g.TX;
    const int64_t tx1 = std::min(g.TX, tx0 + (t1 - t));
    fn(b, ty, tx0, tx1, t - tbase);
    t += tx1 - tx0;
  }
}

// Channels ahead whose patch rows the input transform prefetches: the rows of one tile group are a few lines
// in each of 4 rows per plane, too short for the hardware prefetcher (docs/kernels.md, "Figures behind the
// kernel constants").
constexpr int64_t kPrefetchAhead = 3;
// Output channels ahead whose two output rows the output transform prefetches for writing (same section).
constexpr int64_t kOutPrefetchAhead = 4;

// One group of up to 16 tiles (one tile row, consecutive columns) over channels [c0, c1): rows[r] is row r of
// the patches in channel c0 (channels `plane` floats apart), ix their first column. kMasked: lm gives each
// load's lanes (borders; a row outside the image has none); else all four rows are inside and every load is
// whole. kSplit: the tiles straddle two panels, stored as head and tail. Channel c's values go c_stride
// floats apart.
template <bool kMasked, bool kSplit>
inline void input_group(const float* const rows[4], int64_t ix, const __mmask16 (&lm)[4][4], int64_t plane,
                        int64_t c0, int64_t c1, float* vq, int64_t c_stride, int64_t xi_stride,
                        int64_t block_stride, __mmask16 head, __mmask16 tail) {
  const __m512i even = _mm512_set_epi32(30, 28, 26, 24, 22, 20, 18, 16, 14, 12, 10, 8, 6, 4, 2, 0);
  const __m512i odd = _mm512_set_epi32(31, 29, 27, 25, 23, 21, 19, 17, 15, 13, 11, 9, 7, 5, 3, 1);
  for (int64_t c = c0; c < c1; ++c) {
    const int64_t off = (c - c0) * plane;
    // The 34 floats of each patch row kPrefetchAhead channels on (integer addresses: past the last channel
    // they point nowhere, which a prefetch never faults on).
    for (int r = 0; r < 4; ++r) {
      const uintptr_t at = reinterpret_cast<uintptr_t>(rows[r]) +
                           static_cast<uintptr_t>((off + kPrefetchAhead * plane + ix) * 4);
      _mm_prefetch(reinterpret_cast<const char*>(at), _MM_HINT_T0);
      _mm_prefetch(reinterpret_cast<const char*>(at + 64), _MM_HINT_T0);
      _mm_prefetch(reinterpret_cast<const char*>(at + 135), _MM_HINT_T0);
    }
    // d[r][s] = patch element (r, s) of the 16 tiles.
    __m512 d[4][4];
#pragma GCC unroll 4
    for (int r = 0; r < 4; ++r) {
      const float* row = rows[r] + off;
      __m512 lo, hi, lo2, hi2;
      if constexpr (kMasked) {
        lo = load_lanes(row, ix, lm[r][0]);
        hi = load_lanes(row, ix + 16, lm[r][1]);
        lo2 = load_lanes(row, ix + 2, lm[r][2]);
        hi2 = load_lanes(row, ix + 18, lm[r][3]);
      } else {
        lo = _mm512_loadu_ps(row + ix);
        hi = _mm512_loadu_ps(row + ix + 16);
        lo2 = _mm512_loadu_ps(row + ix + 2);
        hi2 = _mm512_loadu_ps(row + ix + 18);
      }
      d[r][0] = _mm512_permutex2var_ps(lo, even, hi);
      d[r][1] = _mm512_permutex2var_ps(lo, odd, hi);
      d[r][2] = _mm512_permutex2var_ps(lo2, even, hi2);
      d[r][3] = _mm512_permutex2var_ps(lo2, odd, hi2);
    }
    // B^T d B, B^T = [1 0 -1 0; 0 1 1 0; 0 -1 1 0; 0 1 0 -1]: first down the columns, then along the rows.
    __m512 u[4][4];
#pragma GCC unroll 4
    for (int s = 0; s < 4; ++s) {
      u[0][s] = _mm512_sub_ps(d[0][s], d[2][s]);
      u[1][s] = _mm512_add_ps(d[1][s], d[2][s]);
      u[2][s] = _mm512_sub_ps(d[2][s], d[1][s]);
      u[3][s] = _mm512_sub_ps(d[1][s], d[3][s]);
    }
    float* vc = vq + c * c_stride;
#pragma GCC unroll 4
    for (int i = 0; i < 4; ++i) {
      const __m512 o4[4] = {_mm512_sub_ps(u[i][0], u[i][2]), _mm512_add_ps(u[i][1], u[i][2]),
                            _mm512_sub_ps(u[i][2], u[i][1]), _mm512_sub_ps(u[i][1], u[i][3])};
#pragma GCC unroll 4
      for (int j = 0; j < 4; ++j) {
        float* p = vc + (i * 4 + j) * xi_stride;
        _mm512_mask_storeu_ps(p, head, o4[j]);
        if constexpr (kSplit) _mm512_mask_storeu_ps(p + block_stride - 32, tail, o4[j]);
      }
    }
  }
}

// Channels in blocks of kChannelBlock (outermost: a group's loads touch the pages of only that many planes;
// all channels per group thrashed the TLB on large images), then tile-row segments, then groups of up to 16
// tiles: the masks depend only on the group, the rows only on the tile row, so the channel loop inside does
// loads, permutes, adds and stores only.
constexpr int64_t kChannelBlock = 8;

void wino_input_avx512(const WinoGeom& g, const float* x, int64_t c_begin, int64_t c_end, int64_t t0,
                       int64_t t1, int64_t tbase, float* v, int64_t c_stride, int64_t xi_stride,
                       int64_t block_stride) {
  const int64_t plane = g.H * g.W, C = g.C, H = g.H, W = g.W, pad_h = g.pad_h, pad_w = g.pad_w;
  for (int64_t c0 = c_begin; c0 < c_end; c0 += kChannelBlock) {
    const int64_t c1 = std::min(c_end, c0 + kChannelBlock);
    for_row_segments(g, t0, t1, tbase, [=](int64_t b, int64_t ty, int64_t tx0, int64_t tx1, int64_t q0) {
      const float* rows[4];
      bool row_in[4], all_rows = true;
      for (int r = 0; r < 4; ++r) {
        const int64_t iy = 2 * ty - pad_h + r;
        row_in[r] = iy >= 0 && iy < H;
        all_rows = all_rows && row_in[r];
        rows[r] = x + (b * C + c0) * plane + (row_in[r] ? iy * W : 0);
      }
      for (int64_t tx = tx0; tx < tx1; tx += 16) {
        const int64_t n = std::min<int64_t>(16, tx1 - tx), ix = 2 * tx - pad_w;
        __mmask16 lm[4][4];  // [row][load]: the loads at ix, ix + 16, ix + 2, ix + 18
        for (int r = 0; r < 4; ++r) {
          lm[r][0] = row_in[r] ? row_lanes(ix, W) : 0;
          lm[r][1] = row_in[r] ? row_lanes(ix + 16, W) : 0;
          lm[r][2] = row_in[r] ? row_lanes(ix + 2, W) : 0;
          lm[r][3] = row_in[r] ? row_lanes(ix + 18, W) : 0;
        }
        const bool whole = all_rows && ix >= 0 && ix + 34 <= W;
        // Tiles q .. q+n-1 of the panels: a panel boundary inside them splits the store in two.
        const int64_t q = q0 + (tx - tx0), lane = q & 31, room = 32 - lane;
        const __mmask16 all = first_lanes(n), head = first_lanes(std::min(n, room));
        const __mmask16 tail = static_cast<__mmask16>(all & ~head);
        float* vq = v + (q >> 5) * block_stride + lane;
        if (tail)
          input_group<true, true>(rows, ix, lm, plane, c0, c1, vq, c_stride, xi_stride, block_stride, head,
                                  tail);
        else if (whole)
          input_group<false, false>(rows, ix, lm, plane, c0, c1, vq, c_stride, xi_stride, block_stride, head,
                                    tail);
        else
          input_group<true, false>(rows, ix, lm, plane, c0, c1, vq, c_stride, xi_stride, block_stride, head,
                                   tail);
      }
    });
  }
}

// One group of up to 16 tiles of one tile row and one channel, on the output side.
struct OutGroup {
  int64_t b, o;
  int64_t at;          // the group's first output in the (b, o) plane of y (or gy)
  bool second_row;     // whether the tiles' second output row is inside OH
  int64_t q;           // the first tile's index relative to tbase
  __mmask16 mask;      // lanes of the group's tiles
  __mmask16 mlo, mhi;  // lanes of its 32 output columns inside OW
};

// The output side's loop: channels [o_begin, o_end) in blocks of kChannelBlock outermost (as in
// wino_input_avx512, for the pages of y), then tile-row segments of [t0, t1), then groups of up to 16 tiles,
// then the block's channels, calling fn(OutGroup).
template <class Fn>
inline void for_output_groups(const WinoGeom& g, int64_t o_begin, int64_t o_end, int64_t t0, int64_t t1,
                              int64_t tbase, Fn&& fn) {
  const int64_t OH = g.OH, OW = g.OW;
  for (int64_t o0 = o_begin; o0 < o_end; o0 += kChannelBlock) {
    const int64_t o1 = std::min(o_end, o0 + kChannelBlock);
    for_row_segments(g, t0, t1, tbase, [=, &fn](int64_t b, int64_t ty, int64_t tx0, int64_t tx1, int64_t q0) {
      const int64_t oy = 2 * ty;
      const bool second_row = oy + 1 < OH;
      for (int64_t tx = tx0; tx < tx1; tx += 16) {
        const int64_t n = std::min<int64_t>(16, tx1 - tx), q = q0 + (tx - tx0);
        const int64_t ox = 2 * tx, cols = std::min<int64_t>(2 * n, OW - ox);
        const __mmask16 mask = first_lanes(n), mlo = first_lanes(cols), mhi = first_lanes(cols - 16);
        for (int64_t o = o0; o < o1; ++o) fn(OutGroup{b, o, oy * OW + ox, second_row, q, mask, mlo, mhi});
      }
    });
  }
}

void wino_output_avx512(const WinoGeom& g, const float* m, int64_t xi_stride, int64_t ldm, int64_t tbase,
                        const float* bias, int64_t o_begin, int64_t o_end, int64_t t0, int64_t t1, float* y) {
  // Interleave a (even columns) and b (odd columns): lanes 0..15 and 16..31 of the output row.
  const __m512i lo_idx = _mm512_set_epi32(23, 7, 22, 6, 21, 5, 20, 4, 19, 3, 18, 2, 17, 1, 16, 0);
  const __m512i hi_idx = _mm512_set_epi32(31, 15, 30, 14, 29, 13, 28, 12, 27, 11, 26, 10, 25, 9, 24, 8);
  const int64_t O = g.O, OW = g.OW, plane = g.OH * g.OW;  // by value, as in wino_input_avx512
  for_output_groups(g, o_begin, o_end, t0, t1, tbase, [=](const OutGroup& u) {
    const __m512 vb = _mm512_set1_ps(bias ? bias[u.o] : 0.f);
    const float* mo = m + u.o * ldm + u.q;
    __m512 mm[16];
#pragma GCC unroll 16
    for (int xi = 0; xi < 16; ++xi) mm[xi] = _mm512_maskz_loadu_ps(u.mask, mo + xi * xi_stride);
    // A^T M A, A^T = [1 1 1 0; 0 1 -1 -1]: first down the columns, then along the rows.
    __m512 s[2][4];
#pragma GCC unroll 4
    for (int j = 0; j < 4; ++j) {
      s[0][j] = _mm512_add_ps(_mm512_add_ps(mm[j], mm[4 + j]), mm[8 + j]);
      s[1][j] = _mm512_sub_ps(_mm512_sub_ps(mm[4 + j], mm[8 + j]), mm[12 + j]);
    }
    float* dst = y + (u.b * O + u.o) * plane + u.at;
    // Both output rows of the group kOutPrefetchAhead channels on, for writing (integer addresses, as above).
    const uintptr_t ahead =
        reinterpret_cast<uintptr_t>(dst) + static_cast<uintptr_t>(kOutPrefetchAhead * plane * 4);
    for (int r = 0; r < 2; ++r) {
      _mm_prefetch(reinterpret_cast<const char*>(ahead + r * OW * 4), _MM_HINT_ET0);
      _mm_prefetch(reinterpret_cast<const char*>(ahead + r * OW * 4 + 127), _MM_HINT_ET0);
    }
#pragma GCC unroll 2
    for (int r = 0; r < 2; ++r) {
      if (r == 1 && !u.second_row) break;
      const __m512 e = _mm512_add_ps(_mm512_add_ps(_mm512_add_ps(s[r][0], s[r][1]), s[r][2]), vb);
      const __m512 f = _mm512_add_ps(_mm512_sub_ps(_mm512_sub_ps(s[r][1], s[r][2]), s[r][3]), vb);
      _mm512_mask_storeu_ps(dst + r * OW, u.mlo, _mm512_permutex2var_ps(e, lo_idx, f));
      if (u.mhi) _mm512_mask_storeu_ps(dst + r * OW + 16, u.mhi, _mm512_permutex2var_ps(e, hi_idx, f));
    }
  });
}

// The adjoint of the output transform, for the weight gradient: GY_xi(o, t) = (A Y A^T)_xi of the tile's 2 x
// 2 output gradients Y (zero past OH, OW), A = [1 0; 1 1; 1 -1; 0 -1], to out[xi*xi_stride + o*o_stride + t -
// tbase].
void wino_grad_avx512(const WinoGeom& g, const float* gy, int64_t o_begin, int64_t o_end, int64_t t0,
                      int64_t t1, int64_t tbase, float* out, int64_t o_stride, int64_t xi_stride) {
  const __m512i even = _mm512_set_epi32(30, 28, 26, 24, 22, 20, 18, 16, 14, 12, 10, 8, 6, 4, 2, 0);
  const __m512i odd = _mm512_set_epi32(31, 29, 27, 25, 23, 21, 19, 17, 15, 13, 11, 9, 7, 5, 3, 1);
  const int64_t O = g.O, OW = g.OW, plane = g.OH * g.OW;  // by value, as in wino_input_avx512
  for_output_groups(g, o_begin, o_end, t0, t1, tbase, [=](const OutGroup& u) {
    const float* src = gy + (u.b * O + u.o) * plane + u.at;
    __m512 y[2][2];  // [row][column parity]
#pragma GCC unroll 2
    for (int r = 0; r < 2; ++r) {
      if (r == 1 && !u.second_row) {
        y[1][0] = y[1][1] = _mm512_setzero_ps();
        break;
      }
      const __m512 lo = _mm512_maskz_loadu_ps(u.mlo, src + r * OW);
      const __m512 hi = _mm512_maskz_loadu_ps(u.mhi, src + r * OW + 16);
      y[r][0] = _mm512_permutex2var_ps(lo, even, hi);
      y[r][1] = _mm512_permutex2var_ps(lo, odd, hi);
    }
    __m512 a[4][2];  // A Y
#pragma GCC unroll 2
    for (int j = 0; j < 2; ++j) {
      a[0][j] = y[0][j];
      a[1][j] = _mm512_add_ps(y[0][j], y[1][j]);
      a[2][j] = _mm512_sub_ps(y[0][j], y[1][j]);
      a[3][j] = _mm512_sub_ps(_mm512_setzero_ps(), y[1][j]);
    }
    float* dst = out + u.o * o_stride + u.q;
#pragma GCC unroll 4
    for (int i = 0; i < 4; ++i) {  // (A Y) A^T
      _mm512_mask_storeu_ps(dst + (i * 4 + 0) * xi_stride, u.mask, a[i][0]);
      _mm512_mask_storeu_ps(dst + (i * 4 + 1) * xi_stride, u.mask, _mm512_add_ps(a[i][0], a[i][1]));
      _mm512_mask_storeu_ps(dst + (i * 4 + 2) * xi_stride, u.mask, _mm512_sub_ps(a[i][0], a[i][1]));
      _mm512_mask_storeu_ps(dst + (i * 4 + 3) * xi_stride, u.mask,
                            _mm512_sub_ps(_mm512_setzero_ps(), a[i][1]));
    }
  });
}

void wino_weights_avx512(const float* packed, int64_t C, int mr, float* u, int64_t xi_stride) {
  const __mmask16 rows = first_lanes(mr);
  for (int64_t c = 0; c < C; ++c) {
    __m512 g[9];
    for (int k = 0; k < 9; ++k) g[k] = _mm512_maskz_loadu_ps(rows, packed + (c * 9 + k) * mr);
    const __m512 half = _mm512_set1_ps(0.5f);
    __m512 gg[4][3];  // G g, G = [1 0 0; 1/2 1/2 1/2; 1/2 -1/2 1/2; 0 0 1]
    for (int k = 0; k < 3; ++k) {
      gg[0][k] = g[k];
      gg[1][k] = _mm512_mul_ps(half, _mm512_add_ps(_mm512_add_ps(g[k], g[3 + k]), g[6 + k]));
      gg[2][k] = _mm512_mul_ps(half, _mm512_add_ps(_mm512_sub_ps(g[k], g[3 + k]), g[6 + k]));
      gg[3][k] = g[6 + k];
    }
    float* dst = u + c * mr;
    for (int r = 0; r < 4; ++r) {  // (G g) G^T
      const __m512 e = _mm512_mul_ps(half, _mm512_add_ps(_mm512_add_ps(gg[r][0], gg[r][1]), gg[r][2]));
      const __m512 f = _mm512_mul_ps(half, _mm512_add_ps(_mm512_sub_ps(gg[r][0], gg[r][1]), gg[r][2]));
      _mm512_mask_storeu_ps(dst + (r * 4 + 0) * xi_stride, rows, gg[r][0]);
      _mm512_mask_storeu_ps(dst + (r * 4 + 1) * xi_stride, rows, e);
      _mm512_mask_storeu_ps(dst + (r * 4 + 2) * xi_stride, rows, f);
      _mm512_mask_storeu_ps(dst + (r * 4 + 3) * xi_stride, rows, gg[r][2]);
    }
  }
}

}  // namespace

void fill_winograd_avx512(ConvUkernels& ck) {
  ck.wino.input = &wino_input_avx512;
  ck.wino.output = &wino_output_avx512;
  ck.wino.weights = &wino_weights_avx512;
  ck.wino.grad = &wino_grad_avx512;
}

}  // namespace kg::kernels_detail

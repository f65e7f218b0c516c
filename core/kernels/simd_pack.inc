// GEMM packing routines (gemm.h layouts) written once over the vector vocabulary (see simd_elementwise.inc)
// plus vgather/vgather_n. Textually included inside the anonymous namespace of avx2/pack_avx2.cpp,
// avx512/pack_avx512.cpp and ref/pack_scalar.cpp (kW = 1), so each copy has internal linkage and its own flags.

// int32 gather offsets: stride * kW floats * 4 bytes must stay below 2^31.
constexpr int64_t kMaxGatherStride = (int64_t(1) << 31) / 4 / 16 - 1;

constexpr int64_t kPrefetchRows = 4;

inline void copy_n(float* d, const float* s, int64_t n) {
  int64_t t = 0;
  for (; t + kW <= n; t += kW) vstoreu(d + t, vloadu(s + t));
  if (t < n) vstore_n(d + t, vload_n(s + t, n - t), n - t);
}
inline void fill_n(float* d, float v, int64_t n) {
  const vf vv = vset1(v);
  int64_t t = 0;
  for (; t + kW <= n; t += kW) vstoreu(d + t, vv);
  if (t < n) vstore_n(d + t, vv, n - t);
}
// d[t] = s[t * stride], t < n.
inline void gather_n(float* d, const float* s, int64_t stride, int64_t n) {
  if (stride > kMaxGatherStride) {
    for (int64_t t = 0; t < n; ++t) d[t] = s[t * stride];
    return;
  }
  int64_t t = 0;
  for (; t + kW <= n; t += kW) vstoreu(d + t, vgather(s + t * stride, stride));
  if (t < n) vstore_n(d + t, vgather_n(s + t * stride, stride, n - t), n - t);
}

void pack_a_impl(float* dst, const float* a, int64_t lda, bool trans, int64_t i0, int64_t mc, int64_t p0, int64_t kc,
                 int mr) {
  if (trans) {
    // op(A) = A^T: depth step p is row p0 + p of A. Walk each such row once (contiguous, the next rows requested
    // ahead), cutting it into the mr-wide panels, as pack_b_impl does for plain B. Panel by panel, each of the kc
    // rows was a new line lda floats on, and the lines came again for the next panel once evicted (at lda 1024
    // they share L1 and L2 sets). pack_a of an n x n A^T, one thread, all blocks, best of 20-40 passes: n = 1024
    // 5.2-5.7 -> 7.9-9.4 elements/ns, 2048 4.7-5.1 -> 7.7-8.9, 1000 7.2-8.0 -> 8.6-9.8, 512 6.5-7.9 -> 10.0-10.6,
    // 64 (hot) 10.0-10.5 -> 8.5-9.5; without the row prefetch 5.4-8.9.
    for (int64_t p = 0; p < kc; ++p) {
      const float* src = a + (p0 + p) * lda + i0;
      if (p + kPrefetchRows < kc)
        for (int64_t j = 0; j < mc; j += 16) __builtin_prefetch(src + kPrefetchRows * lda + j, 0, 3);
      for (int64_t r = 0; r < mc; r += mr) {
        const int64_t rows = mc - r < mr ? mc - r : mr;
        float* dp = dst + r * kc + p * mr;
        copy_n(dp, src + r, rows);
        if (rows < mr) fill_n(dp + rows, 0.f, mr - rows);
      }
    }
    return;
  }
  for (int64_t r = 0; r < mc; r += mr) {
    const int64_t rows = mc - r < mr ? mc - r : mr;
    float* d = dst + r * kc;
    for (int64_t p = 0; p < kc; ++p) {
      float* dp = d + p * mr;
      gather_n(dp, a + (i0 + r) * lda + p0 + p, lda, rows);
      if (rows < mr) fill_n(dp + rows, 0.f, mr - rows);
    }
  }
}

void pack_b_impl(float* dst, const float* b, int64_t ldb, bool trans, int64_t p0, int64_t kc, int64_t j0, int64_t nc,
                 int nr) {
  if (!trans) {
    // Walk each source row once (contiguous), cutting it into the nr-wide panels.
    for (int64_t p = 0; p < kc; ++p) {
      const float* src = b + (p0 + p) * ldb + j0;
      // Rows far apart (large ldb) each start a new stream the hardware prefetcher picks up late: request the
      // row kPrefetchRows ahead now, one cache line at a time.
      if (p + kPrefetchRows < kc)
        for (int64_t j = 0; j < nc; j += 16) __builtin_prefetch(src + kPrefetchRows * ldb + j, 0, 3);
      for (int64_t r = 0; r < nc; r += nr) {
        const int64_t cols = nc - r < nr ? nc - r : nr;
        float* dp = dst + r * kc + p * nr;
        copy_n(dp, src + r, cols);
        if (cols < nr) fill_n(dp + cols, 0.f, nr - cols);
      }
    }
    return;
  }
  for (int64_t r = 0; r < nc; r += nr) {
    const int64_t cols = nc - r < nr ? nc - r : nr;
    float* d = dst + r * kc;
    for (int64_t p = 0; p < kc; ++p) {
      gather_n(d + p * nr, b + (j0 + r) * ldb + p0 + p, ldb, cols);
      if (cols < nr) fill_n(d + p * nr + cols, 0.f, nr - cols);
    }
  }
}

// Writes len values (src[t * stride], or the constant when src is null) to packed columns [jj, jj+len) of the
// depth row whose first panel starts at drow; panel q of that row is at drow + q * nr * kc.
inline void put_run(float* drow, int64_t kc, int nr, int64_t jj, const float* src, int64_t stride, float value,
                    int64_t len) {
  if (len <= 0) return;
  int64_t q = jj / nr, o = jj - q * nr;
  while (len > 0) {
    const int64_t cnt = nr - o < len ? nr - o : len;
    float* d = drow + q * nr * kc + o;
    if (!src)
      fill_n(d, value, cnt);
    else if (stride == 1)
      copy_n(d, src, cnt);
    else
      gather_n(d, src, stride, cnt);
    if (src) src += cnt * stride;
    len -= cnt;
    ++q;
    o = 0;
  }
}

void pack_im2col_impl(float* dst, const Im2colGeom& g, int64_t p0, int64_t kc, int64_t j0, int64_t nc, int nr) {
  const int64_t KK = g.KH * g.KW, CKK = g.C * KK;
  const int64_t padded = (nc + nr - 1) / nr * nr;
  const int64_t oh0 = j0 / g.OW, ow0 = j0 - oh0 * g.OW;
  for (int64_t p = 0; p < kc; ++p) {
    const int64_t k = p0 + p;
    float* drow = dst + p * nr;
    if (k >= CKK) {  // the ones row of the folded bias
      put_run(drow, kc, nr, 0, nullptr, 0, 1.f, nc);
      put_run(drow, kc, nr, nc, nullptr, 0, 0.f, padded - nc);
      continue;
    }
    const int64_t c = k / KK, kh = (k - c * KK) / g.KW, kw = k - c * KK - kh * g.KW;
    const float* plane = g.x + c * g.H * g.W;
    int64_t jj = 0, oh = oh0, ow = ow0;
    while (jj < nc) {
      const int64_t seg = g.OW - ow < nc - jj ? g.OW - ow : nc - jj;
      const int64_t ih = oh * g.stride_h - g.pad_h + kh * g.dil_h;
      if (ih < 0 || ih >= g.H) {
        put_run(drow, kc, nr, jj, nullptr, 0, 0.f, seg);
      } else {
        const int64_t sw = g.stride_w;
        const int64_t iw0 = ow * sw - g.pad_w + kw * g.dil_w;  // input column of segment element t: iw0 + t*sw
        int64_t t_lo = iw0 >= 0 ? 0 : (-iw0 + sw - 1) / sw;
        int64_t t_hi = g.W - iw0 > 0 ? (g.W - iw0 + sw - 1) / sw : 0;
        if (t_lo > seg) t_lo = seg;
        if (t_hi > seg) t_hi = seg;
        if (t_hi < t_lo) t_hi = t_lo;
        put_run(drow, kc, nr, jj, nullptr, 0, 0.f, t_lo);
        put_run(drow, kc, nr, jj + t_lo, plane + ih * g.W + iw0 + t_lo * sw, sw, 0.f, t_hi - t_lo);
        put_run(drow, kc, nr, jj + t_hi, nullptr, 0, 0.f, seg - t_hi);
      }
      jj += seg;
      ow = 0;
      ++oh;
    }
    put_run(drow, kc, nr, nc, nullptr, 0, 0.f, padded - nc);
  }
}

void pack_gather_b_impl(float* dst, const float* x, const int64_t* row_base, const int32_t* col_off, int64_t p0,
                        int64_t kc, int64_t j0, int64_t nc, int nr) {
  for (int64_t r = 0; r < nc; r += nr) {
    const int64_t cols = nc - r < nr ? nc - r : nr;
    const int32_t* off = col_off + j0 + r;
    float* d = dst + r * kc;
    for (int64_t p = 0; p < kc; ++p) {
      const float* base = x + row_base[p0 + p];
      float* dp = d + p * nr;
      int64_t t = 0;
      for (; t + kW <= cols; t += kW) vstoreu(dp + t, vgather_idx(base, off + t));
      if (t < cols) vstore_n(dp + t, vgather_idx_n(base, off + t, cols - t), cols - t);
      if (cols < nr) fill_n(dp + cols, 0.f, nr - cols);
    }
  }
}

// The weights' rows for the next few output channels are rows * kk floats apart (18 KB at 512 channels): too far
// for the hardware prefetcher, so they are fetched this many channels ahead.
constexpr int64_t kFlippedPrefetchO = 4;
// Prefetches the mr x kk block of output channel o + kFlippedPrefetchO (integer arithmetic: past the last channel
// the address lies outside w; a prefetch never faults).
inline void prefetch_flipped_block(const float* src, int64_t rows, int64_t kk, int64_t nrows) {
  const uintptr_t ahead = reinterpret_cast<uintptr_t>(src) + sizeof(float) * kFlippedPrefetchO * rows * kk;
  for (int64_t b = 0; b < nrows * kk * 4; b += 64) __builtin_prefetch(reinterpret_cast<const void*>(ahead + b), 0, 3);
}

void pack_a_flipped_impl(float* dst, const float* w, int64_t rows_total, int64_t kk, int64_t i0, int64_t mc,
                         int64_t p0, int64_t kc, int mr) {
  for (int64_t r0 = 0; r0 < mc; r0 += mr) {
    const int64_t rows = mc - r0 < mr ? mc - r0 : mr;
    float* d = dst + r0 * kc;
    int64_t o = p0 / kk, t = p0 - o * kk;
    for (int64_t p = 0; p < kc; ++p) {
      // Rows c .. c+rows-1 of depth step (o, t): kk floats apart in w.
      const float* src = w + (o * rows_total + i0 + r0) * kk + (kk - 1 - t);
      if (t == 0) prefetch_flipped_block(src, rows_total, kk, rows);
      float* dp = d + p * mr;
      for (int64_t i = 0; i < rows; ++i) dp[i] = src[i * kk];
      for (int64_t i = rows; i < mr; ++i) dp[i] = 0.f;
      if (++t == kk) t = 0, ++o;
    }
  }
}

void fill_pack_fns(GemmUkernel& uk) {
  uk.pack_a_flipped = &pack_a_flipped_impl;
  uk.pack_gather_b = &pack_gather_b_impl;
  uk.pack_a = &pack_a_impl;
  uk.pack_b = &pack_b_impl;
  uk.pack_im2col = &pack_im2col_impl;
}

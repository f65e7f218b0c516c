// knn_feature_graph (declared in nn/kgpose/graph_embedding.h): exact k-NN in feature space by blocked GEMM
// and a fused per-row top-k. Each work item is a block of rows of one sample; it computes the distances of
// those rows one column tile at a time (the project's SGEMM over augmented features, serial inside
// parallel_for, into a tile that stays in L2) and scans the tile while it is hot, keeping a small sorted list
// of the k-1 best (distance, index) pairs per row. No (rows × N) matrix is stored and no row is ever sorted
// in full.
#include <algorithm>
#include <string>
#include <type_traits>
#include <vector>

#include "core/check.h"
#include "core/kernels/kernels.h"
#include "core/kernels/ref/elementwise.h"
#include "core/ops.h"
#include "core/parallel.h"
#include "nn/kgpose/graph_embedding.h"

namespace kg::nn::kgpose {
namespace {

// Rows per work item, a multiple of the AVX-512 micro-kernel's 14 rows: every item packs all of x once as the
// GEMM's B operand, so more rows mean less packing (224: 8% of the time at 112 rows, halved).
constexpr int64_t kMaxRows = 224;
constexpr int64_t kTileCols = 512;  // columns per GEMM tile: 224 x 512 floats = 448 KiB, inside the 2 MiB L2

// The k-1 best neighbours of one row other than itself, ascending by (distance, index); cnt <= want.
template <typename T>
struct RowBest {
  T* d;
  int32_t* j;  // N < 2^31 (checked)
  int64_t cnt;
};

// Scans one tile row of distances d (columns [j0, j0 + n)), skipping j = i, into the sorted list: the kernel
// table's topk_scan for f32 (AVX-512: one vector compare per 16 distances against the worst, the sorted list
// in registers; a plain loop compiled to SSE was 60% of the k-NN), its ref (the same rule and visiting order,
// so the same neighbours) for f64.
template <typename T>
void scan_row(RowBest<T>& b, int64_t want, int64_t i, const T* d, int64_t j0, int64_t n) {
  if constexpr (std::is_same_v<T, float>)
    b.cnt = kernels().topk_scan(b.d, b.j, b.cnt, want, d, n, j0, i);
  else
    b.cnt = ref::topk_scan_ref<T>(b.d, b.j, b.cnt, want, d, n, j0, i);
}

// The original exact rule for a row whose list could not be filled from finite distances (NaN or infinite
// features): order every other point by (distance, index) under a total order that puts NaN last.
template <typename T>
void fallback_row(const T* x, const T* sq, int64_t C, int64_t N, int64_t i, int64_t want, int64_t* out) {
  std::vector<std::pair<T, int64_t>> all;
  all.reserve(static_cast<size_t>(N));
  for (int64_t j = 0; j < N; ++j) {
    if (j == i) continue;
    T dot = 0;
    for (int64_t c = 0; c < C; ++c) dot += x[c * N + i] * x[c * N + j];
    all.emplace_back((sq[i] + sq[j]) - T(2) * dot, j);
  }
  auto less = [](const std::pair<T, int64_t>& a, const std::pair<T, int64_t>& b) {
    const bool an = a.first != a.first, bn = b.first != b.first;
    if (an != bn) return bn;  // non-NaN before NaN
    if (!an && a.first != b.first) return a.first < b.first;
    return a.second < b.second;
  };
  std::partial_sort(all.begin(), all.begin() + want, all.end(), less);
  for (int64_t m = 0; m < want; ++m) out[m] = all[static_cast<size_t>(m)].second;
}

// tile (R, n) = a[:, r0:r0+R]ᵀ b[:, j0:j0+n] over the D = C + 2 augmented channels of one sample, where
// a = (x; |x|²; 1) and b = (−2x; 1; |x|²): one GEMM gives |x_i|² − 2 x_iᵀx_j + |x_j|² itself, so the scan
// only compares (the 2 extra channels cost 3% of the GEMM at C = 64; the scan's arithmetic was a third of
// the time). Duplicate points get bit-identical distances (same arithmetic), so index order breaks their tie.
void fill_tile(float* tile, const float* a, const float* b, int64_t D, int64_t N, int64_t r0, int64_t R,
               int64_t j0, int64_t n) {
  kernels().sgemm(true, false, R, n, D, 1.f, a + r0, N, b + j0, N, 0.f, tile, n);
}
void fill_tile(double* tile, const double* a, const double* b, int64_t D, int64_t N, int64_t r0, int64_t R,
               int64_t j0, int64_t n) {
  std::fill(tile, tile + R * n, 0.0);
  for (int64_t r = 0; r < R; ++r)
    for (int64_t c = 0; c < D; ++c) {
      const double v = a[c * N + r0 + r];
      const double* br = b + c * N + j0;
      double* tr = tile + r * n;
      for (int64_t q = 0; q < n; ++q) tr[q] += v * br[q];
    }
}

template <typename T>
void knn_impl(const Tensor& x, int64_t k, int64_t chunk, const Tensor& out) {
  const int64_t B = x.size(0), C = x.size(1), N = x.size(2);
  const int64_t want = k - 1;
  const int64_t R = std::min(chunk, kMaxRows), row_blocks = (N + R - 1) / R;
  const int64_t cols = std::min(kTileCols, N);
  Tensor xc = x.contiguous();
  const T* xp = xc.data<T>();
  const int64_t D = C + 2;
  std::vector<T> sq(static_cast<size_t>(B * N), T(0)), aug_a(static_cast<size_t>(B * D * N)),
      aug_b(aug_a.size());
  for (int64_t b = 0; b < B; ++b) {
    T* s = sq.data() + b * N;
    T* pa = aug_a.data() + b * D * N;
    T* pb = aug_b.data() + b * D * N;
    for (int64_t c = 0; c < C; ++c) {
      const T* xr = xp + (b * C + c) * N;
      for (int64_t n = 0; n < N; ++n) {
        s[n] += xr[n] * xr[n];
        pa[c * N + n] = xr[n];
        pb[c * N + n] = T(-2) * xr[n];
      }
    }
    std::copy(s, s + N, pa + C * N);
    std::fill(pa + (C + 1) * N, pa + D * N, T(1));
    std::fill(pb + C * N, pb + (C + 1) * N, T(1));
    std::copy(s, s + N, pb + (C + 1) * N);
  }
  int64_t* op = out.data<int64_t>();
  // Tiny graphs (tests, gradchecks) stay on one thread: about 2^20 multiply-adds per chunk at least.
  const int64_t grain = std::max<int64_t>(1, (int64_t{1} << 20) / std::max<int64_t>(R * N * D, 1));
  parallel_for(0, B * row_blocks, grain, [&](int64_t w0, int64_t w1) {
    std::vector<T> tile(static_cast<size_t>(R * cols));
    std::vector<T> bd(static_cast<size_t>(R * std::max<int64_t>(want, 1)));
    std::vector<int32_t> bj(bd.size());
    std::vector<RowBest<T>> best(static_cast<size_t>(R));
    for (int64_t w = w0; w < w1; ++w) {
      const int64_t b = w / row_blocks, r0 = (w % row_blocks) * R, rows = std::min(R, N - r0);
      const T* xb = xp + b * C * N;
      const T* sb = sq.data() + b * N;
      for (int64_t r = 0; r < rows; ++r)
        best[static_cast<size_t>(r)] = RowBest<T>{bd.data() + r * want, bj.data() + r * want, 0};
      if (want > 0) {
        for (int64_t j0 = 0; j0 < N; j0 += cols) {
          const int64_t n = std::min(cols, N - j0);
          fill_tile(tile.data(), aug_a.data() + b * D * N, aug_b.data() + b * D * N, D, N, r0, rows, j0, n);
          for (int64_t r = 0; r < rows; ++r)
            scan_row<T>(best[static_cast<size_t>(r)], want, r0 + r, tile.data() + r * n, j0, n);
        }
      }
      for (int64_t r = 0; r < rows; ++r) {
        const int64_t i = r0 + r;
        int64_t* o = op + (b * N + i) * k;
        o[0] = i;
        const RowBest<T>& rb = best[static_cast<size_t>(r)];
        if (rb.cnt == want) {
          std::copy(rb.j, rb.j + want, o + 1);
        } else {
          fallback_row<T>(xb, sb, C, N, i, want, o + 1);
        }
      }
    }
  });
}

}  // namespace

Tensor knn_feature_graph(const Tensor& feats, int64_t k, int64_t chunk) {
  KG_CHECK(feats.defined() && feats.dim() == 3, "knn_feature_graph: expected feats (B, C, N), got ",
           feats.defined() ? shape_str(feats.shape()) : std::string("undefined"));
  KG_CHECK(feats.dtype() == DType::f32 || feats.dtype() == DType::f64,
           "knn_feature_graph: expected f32 or f64 feats, got ", dtype_name(feats.dtype()));
  const int64_t N = feats.size(2);
  KG_CHECK(k >= 1 && k <= N, "knn_feature_graph: k must be in [1, N = ", N, "], got ", k);
  KG_CHECK(chunk >= 1, "knn_feature_graph: chunk must be >= 1, got ", chunk);
  KG_CHECK(N < (int64_t{1} << 31), "knn_feature_graph: at most 2^31 - 1 points, got N = ", N);
  NoGradGuard no_grad;
  const Tensor x = feats.detach();
  Tensor out = empty({feats.size(0), N, k}, DType::i64);
  if (x.dtype() == DType::f32)
    knn_impl<float>(x, k, chunk, out);
  else
    knn_impl<double>(x, k, chunk, out);
  return out;
}

}  // namespace kg::nn::kgpose

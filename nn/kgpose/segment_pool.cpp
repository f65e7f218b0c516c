// Segment pooling: the mean as a batched GEMM with a one-hot membership matrix (gradient to all members), the
// max as a gather at arg-max indices found without gradient (gradient to the arg-max point).
#include "nn/kgpose/segment_pool.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "core/check.h"
#include "core/ops.h"

namespace kg::nn::kgpose {
namespace {

template <typename T>
void fill_tables(const Tensor& feats, const int64_t* lab, int64_t C, bool include_bg, const Tensor& onehot,
                 const Tensor& argidx) {
  const int64_t B = feats.size(0), D = feats.size(1), N = feats.size(2);
  const T* f = feats.data<T>();
  T* oh = onehot.data<T>();
  int64_t* ai = argidx.data<int64_t>();
  std::vector<T> best(static_cast<size_t>(C));
  std::vector<char> seen(static_cast<size_t>(C));
  for (int64_t b = 0; b < B; ++b) {
    const int64_t* lb = lab + b * N;
    for (int64_t n = 0; n < N; ++n)
      if (include_bg || lb[n] != 0) oh[(b * N + n) * C + lb[n]] = T(1);
    for (int64_t d = 0; d < D; ++d) {
      const T* row = f + (b * D + d) * N;
      int64_t* out = ai + (b * D + d) * C;
      std::fill(seen.begin(), seen.end(), 0);
      for (int64_t c = 0; c < C; ++c) out[c] = 0;  // empty segments: any valid index, never read back
      for (int64_t n = 0; n < N; ++n) {
        const int64_t c = lb[n];
        if (!include_bg && c == 0) continue;
        if (!seen[static_cast<size_t>(c)] || row[n] > best[static_cast<size_t>(c)]) {
          seen[static_cast<size_t>(c)] = 1;
          best[static_cast<size_t>(c)] = row[n];
          out[c] = n;
        }
      }
    }
  }
}

}  // namespace

Tensor segment_pool(const Tensor& feats, const Tensor& labels, int64_t num_classes, bool include_background) {
  KG_CHECK(
      feats.defined() && feats.dim() == 3 && (feats.dtype() == DType::f32 || feats.dtype() == DType::f64),
      "segment_pool: expected feats (B, D, N) f32/f64, got ",
      feats.defined() ? shape_str(feats.shape()) + " " + dtype_name(feats.dtype())
                      : std::string("undefined"));
  const int64_t B = feats.size(0), N = feats.size(2), C = num_classes;
  KG_CHECK(labels.defined() && labels.dtype() == DType::i64 && labels.dim() == 2 && labels.size(0) == B &&
               labels.size(1) == N,
           "segment_pool: expected labels (", B, ", ", N, ") i64, got ",
           labels.defined() ? shape_str(labels.shape()) + " " + dtype_name(labels.dtype())
                            : std::string("undefined"));
  KG_CHECK(C >= 1, "segment_pool: num_classes must be >= 1, got ", C);
  const Tensor lab = labels.contiguous();
  const int64_t* lp = lab.data<int64_t>();
  for (int64_t i = 0; i < B * N; ++i)
    KG_CHECK(lp[i] >= 0 && lp[i] < C, "segment_pool: label ", lp[i], " at (", i / N, ", ", i % N,
             ") is outside [0, ", C, ")");

  Tensor onehot = zeros({B, N, C}, feats.dtype());
  Tensor argidx = empty({B, feats.size(1), C}, DType::i64);
  {
    NoGradGuard no_grad;
    const Tensor f = feats.detach().contiguous();
    if (f.dtype() == DType::f32)
      fill_tables<float>(f, lp, C, include_background, onehot, argidx);
    else
      fill_tables<double>(f, lp, C, include_background, onehot, argidx);
  }
  // Mean: (B, D, N) x (B, N, C) -> (B, D, C), divided by the member counts (empty segments stay 0).
  const Tensor counts = clamp(sum(onehot, {1}, true), 1.0, INFINITY);  // (B, 1, C)
  const Tensor seg_mean = div(bmm(feats, onehot), counts);
  const Tensor seg_max = gather(feats, 2, argidx);  // (B, D, C)
  Tensor mean_pt = gather_points(seg_mean, lab);    // (B, D, N)
  Tensor max_pt = gather_points(seg_max, lab);
  if (!include_background) {
    // Background points read class 0's entry: its mean is 0 (no members), its max is a placeholder.
    const Tensor fg = logical_not(eq(lab, 0.0)).to(feats.dtype()).unsqueeze(1);  // (B, 1, N)
    max_pt = mul(max_pt, fg);
  }
  return cat({feats, mean_pt, max_pt}, 1);
}

}  // namespace kg::nn::kgpose

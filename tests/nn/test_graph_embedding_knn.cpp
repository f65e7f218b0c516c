// Blocked k-NN of knn_feature_graph beyond one GEMM tile (several row blocks and column tiles, with tails),
// the exact (distance, index) order across tiles, the NaN fallback, and EdgeConv (fused edge op) against the
// composite gather -> sub -> batch_norm -> mish -> max in training mode.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <set>
#include <utility>
#include <vector>

#include "core/ops.h"
#include "nn/kgpose/graph_embedding.h"
#include "test_util.h"

namespace kg::nn::kgpose {
namespace {

// Exact reference in f64: for every row, self first, then the others sorted by (distance, index).
std::vector<int64_t> brute_force_knn(const Tensor& feats, int64_t k) {
  const int64_t B = feats.size(0), C = feats.size(1), N = feats.size(2);
  const std::vector<double> f = feats.contiguous().to_vector<double>();
  std::vector<int64_t> out(static_cast<size_t>(B * N * k));
  std::vector<std::pair<double, int64_t>> row(static_cast<size_t>(N));
  for (int64_t b = 0; b < B; ++b)
    for (int64_t i = 0; i < N; ++i) {
      row.clear();
      for (int64_t j = 0; j < N; ++j) {
        if (j == i) continue;
        double s = 0;
        for (int64_t c = 0; c < C; ++c) {
          const double t =
              f[static_cast<size_t>((b * C + c) * N + i)] - f[static_cast<size_t>((b * C + c) * N + j)];
          s += t * t;
        }
        row.emplace_back(s, j);
      }
      std::partial_sort(row.begin(), row.begin() + (k - 1), row.end());
      int64_t* o = out.data() + (b * N + i) * k;
      o[0] = i;
      for (int64_t m = 1; m < k; ++m) o[m] = row[static_cast<size_t>(m - 1)].second;
    }
  return out;
}

TEST(KgKnnFeatureGraph, MatchesExactOrderAcrossTilesAndRowBlocks) {
  // N = 1100: three column tiles of 512 (the last a tail) and five row blocks of 224 (the last a tail);
  // B = 2 with different data per sample. Features are integers, so f32 distances are exact and the
  // (distance, index) order must match the f64 reference index for index, ties included.
  Generator gen(21);
  Tensor f = empty({2, 8, 1100});
  float* p = f.data<float>();
  for (int64_t i = 0; i < f.numel(); ++i) p[i] = static_cast<float>(static_cast<int64_t>(gen.randint(7)) - 3);
  // Point 1050 duplicates point 3 (other tile, other row block): each must list the other right after itself.
  for (int64_t c = 0; c < 8; ++c) p[c * 1100 + 1050] = p[c * 1100 + 3];
  const Tensor idx = knn_feature_graph(f, 16);
  const std::vector<int64_t> got = idx.to_vector<int64_t>();
  const std::vector<int64_t> want = brute_force_knn(f, 16);
  int64_t bad = 0, first_bad = -1;
  for (size_t i = 0; i < got.size(); ++i)
    if (got[i] != want[i]) {
      ++bad;
      if (first_bad < 0) first_bad = static_cast<int64_t>(i);
    }
  EXPECT_EQ(bad, 0) << "first mismatch at flat " << first_bad;
  EXPECT_EQ(got[3 * 16 + 1], 1050);
  EXPECT_EQ(got[1050 * 16 + 1], 3);
  // The row block size must not change the result.
  EXPECT_EQ(knn_feature_graph(f, 16, 37).to_vector<int64_t>(), got);
}

TEST(KgKnnFeatureGraph, RandomF32MatchesBruteForceDistances) {
  // Continuous features at C = 64 across tiles: the m-th neighbour's exact distance equals the m-th smallest.
  Generator gen(22);
  const Tensor f = randn({1, 64, 700}, gen);
  const std::vector<int64_t> got = knn_feature_graph(f, 16).to_vector<int64_t>();
  const std::vector<int64_t> want = brute_force_knn(f, 16);
  const std::vector<double> x = f.to_vector<double>();
  auto dist = [&](int64_t i, int64_t j) {
    double s = 0;
    for (int64_t c = 0; c < 64; ++c)
      s += (x[c * 700 + i] - x[c * 700 + j]) * (x[c * 700 + i] - x[c * 700 + j]);
    return s;
  };
  int bad = 0;
  for (int64_t i = 0; i < 700; ++i) {
    if (got[static_cast<size_t>(i * 16)] != i) ++bad;
    for (int64_t m = 1; m < 16; ++m)
      if (std::fabs(dist(i, got[static_cast<size_t>(i * 16 + m)]) -
                    dist(i, want[static_cast<size_t>(i * 16 + m)])) > 1e-3)
        ++bad;
  }
  EXPECT_EQ(bad, 0);
}

TEST(KgKnnFeatureGraph, NanFeaturesRankLastAndRowsStayValid) {
  Generator gen(23);
  Tensor f = randn({1, 4, 40}, gen);
  f.data<float>()[2 * 40 + 5] = NAN;  // point 5 has a NaN channel: its distances are all NaN
  const int64_t k = 40;               // every row must list all points: NaN ones last
  const std::vector<int64_t> id = knn_feature_graph(f, k).to_vector<int64_t>();
  for (int64_t i = 0; i < 40; ++i) {
    const int64_t* row = id.data() + i * k;
    EXPECT_EQ(row[0], i);
    std::set<int64_t> uniq(row, row + k);
    EXPECT_EQ(static_cast<int64_t>(uniq.size()), k) << "row " << i;
    if (i != 5) {
      EXPECT_EQ(row[k - 1], 5) << "row " << i;
    }
  }
  // Row 5 itself: all others at NaN distance, in index order.
  for (int64_t m = 1; m < k; ++m) EXPECT_EQ(id[static_cast<size_t>(5 * k + m)], m <= 5 ? m - 1 : m);
}

TEST(KgEdgeConv, FusedTrainingMatchesCompositeAndUpdatesRunningStats) {
  Generator gen(24);
  EdgeConv ec(EdgeConv::Options{6, 5, 0.1}, gen);
  ec.train(true);
  const EdgeConvTensors t = ec.tensors();
  Tensor x = randn({2, 6, 90}, gen).set_requires_grad();
  const Tensor idx = knn_feature_graph(x.slice(2, 0, 30), 8);  // the sparse case: M = 30 < N = 90
  const Tensor rm = t.bn_running_mean.clone(), rv = t.bn_running_var.clone();
  const Tensor g = randn({2, 5, 30}, gen);
  const Tensor out = ec.forward(x, idx);
  sum(mul(out, g)).backward();
  const Tensor gx = x.grad().clone(), gth = t.theta_w.grad().clone(), gbn = t.bn_w.grad().clone();
  x.zero_grad();
  ec.zero_grad();
  // The composite, written out as EdgeConv was before the fused op.
  const Tensor tx = pointwise_conv(x, t.theta_w, Tensor()), px = pointwise_conv(x, t.phi_w, Tensor());
  const Tensor centre = add(tx, px).slice(2, 0, 30).unsqueeze(3);
  const Tensor e = batch_norm(sub(centre, gather_neighbors(tx, idx)), t.bn_w, t.bn_b, rm, rv, true, 0.1);
  const Tensor ref = max(mish(e), 3).values;
  sum(mul(ref, g)).backward();
  EXPECT_TRUE(test::all_close(out, ref, 1e-5, 1e-5));
  EXPECT_TRUE(test::all_close(t.bn_running_mean, rm, 1e-5, 1e-6));
  EXPECT_TRUE(test::all_close(t.bn_running_var, rv, 1e-5, 1e-6));
  EXPECT_TRUE(test::all_close(gx, x.grad(), 1e-4, 1e-5));
  EXPECT_TRUE(test::all_close(gth, t.theta_w.grad(), 1e-4, 1e-5));
  EXPECT_TRUE(test::all_close(gbn, t.bn_w.grad(), 1e-4, 1e-5));
}

}  // namespace
}  // namespace kg::nn::kgpose

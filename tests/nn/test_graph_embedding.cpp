// Graph embeddings: feature k-NN against brute force, EdgeConv against a naive loop and a f64 gradcheck,
// keypoint-graph embedding against a naive loop, local graph embedding shapes / gradients / errors.
#include "nn/kgpose/graph_embedding.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iostream>
#include <set>
#include <string>
#include <vector>

#include "core/check.h"
#include "core/ops.h"
#include "test_util.h"

namespace kg::nn::kgpose {
namespace {

using test::as_leaf64;

double mish_ref(double v) { return v * std::tanh(std::log1p(std::exp(v))); }

// Checks idx (B, N, k) against exact distances of feats (B, C, N): self first, distinct, and the m-th
// returned distance equals the m-th smallest distance (so ties may be broken either way).
void expect_knn_matches_brute_force(const Tensor& feats, const Tensor& idx, int64_t k) {
  const int64_t B = feats.size(0), C = feats.size(1), N = feats.size(2);
  ASSERT_EQ(idx.shape(), (Shape{B, N, k}));
  ASSERT_EQ(idx.dtype(), DType::i64);
  const std::vector<double> f = feats.contiguous().to_vector<double>();
  const std::vector<int64_t> id = idx.to_vector<int64_t>();
  int bad = 0;
  for (int64_t b = 0; b < B; ++b)
    for (int64_t i = 0; i < N; ++i) {
      std::vector<double> d(static_cast<size_t>(N));
      for (int64_t j = 0; j < N; ++j) {
        double s = 0;
        for (int64_t c = 0; c < C; ++c) {
          const double t = f[(b * C + c) * N + i] - f[(b * C + c) * N + j];
          s += t * t;
        }
        d[static_cast<size_t>(j)] = s;
      }
      std::vector<double> others;
      for (int64_t j = 0; j < N; ++j)
        if (j != i) others.push_back(d[static_cast<size_t>(j)]);
      std::sort(others.begin(), others.end());
      const int64_t* row = id.data() + (b * N + i) * k;
      if (row[0] != i) ++bad;
      std::set<int64_t> uniq(row, row + k);
      if (static_cast<int64_t>(uniq.size()) != k) ++bad;
      for (int64_t m = 1; m < k; ++m)
        if (std::fabs(d[static_cast<size_t>(row[m])] - others[static_cast<size_t>(m - 1)]) > 1e-4) ++bad;
    }
  EXPECT_EQ(bad, 0);
}

TEST(KgKnnFeatureGraph, MatchesBruteForceAcrossChunks) {
  Generator gen(1);
  const Tensor f = randn({2, 5, 300}, gen);
  expect_knn_matches_brute_force(f, knn_feature_graph(f, 16, 64), 16);  // 64 does not divide 300: tail chunk
  expect_knn_matches_brute_force(f, knn_feature_graph(f, 16, 1000), 16);
  EXPECT_EQ(knn_feature_graph(f, 16, 64).to_vector<int64_t>(),
            knn_feature_graph(f, 16, 7).to_vector<int64_t>());
}

TEST(KgKnnFeatureGraph, F64AndNonContiguousInput) {
  Generator gen(2);
  const Tensor stored = randn({2, 90, 4}, gen, 0.0, 1.0, DType::f64);  // (B, N, C)
  const Tensor f = stored.permute({0, 2, 1});                          // (B, C, N) view
  expect_knn_matches_brute_force(f, knn_feature_graph(f, 5, 32), 5);
  expect_knn_matches_brute_force(f, knn_feature_graph(f, 1), 1);
  expect_knn_matches_brute_force(f, knn_feature_graph(f, 90), 90);
}

TEST(KgKnnFeatureGraph, SelfFirstWithDuplicatePoints) {
  // All points equal: every distance is 0, yet each point lists itself first, then the others by index.
  const Tensor f = ones({1, 3, 6});
  const std::vector<int64_t> id = knn_feature_graph(f, 3).to_vector<int64_t>();
  EXPECT_EQ(std::vector<int64_t>(id.begin(), id.begin() + 3), (std::vector<int64_t>{0, 1, 2}));
  EXPECT_EQ(std::vector<int64_t>(id.begin() + 9, id.begin() + 12), (std::vector<int64_t>{3, 0, 1}));
}

TEST(KgKnnFeatureGraph, BadArgumentsThrow) {
  Generator gen(3);
  const Tensor f = randn({1, 3, 10}, gen);
  EXPECT_THROW(knn_feature_graph(f, 0), Error);
  EXPECT_THROW(knn_feature_graph(f, 11), Error);
  EXPECT_THROW(knn_feature_graph(randn({3, 10}, gen), 2), Error);
  EXPECT_THROW(knn_feature_graph(f, 2, 0), Error);
}

TEST(KgKnnFeatureGraph, PaperSizeRuns) {
  // N = 12,800 points of 64 channels: O(N * chunk) memory; prints the time for the report.
  Generator gen(4);
  const Tensor f = randn({1, 64, 12800}, gen);
  const auto t0 = std::chrono::steady_clock::now();
  const Tensor idx = knn_feature_graph(f, 16);
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::cout << "[ timing ] knn_feature_graph B=1 C=64 N=12800 k=16: " << s << " s\n";
  ASSERT_EQ(idx.shape(), (Shape{1, 12800, 16}));
  const std::vector<int64_t> id = idx.to_vector<int64_t>();
  for (int64_t i = 0; i < 12800; i += 997) EXPECT_EQ(id[static_cast<size_t>(i * 16)], i);
}

TEST(KgEdgeConv, MatchesNaiveLoopInEval) {
  Generator gen(5);
  EdgeConv ec(EdgeConv::Options{3, 4, 0.1}, gen);
  ec.eval();  // running stats mean 0 / var 1: BN is a division by sqrt(1 + eps)
  const Tensor x = randn({2, 3, 10}, gen);
  const Tensor idx = knn_feature_graph(x, 4);
  const Tensor out = ec.forward(x, idx);
  ASSERT_EQ(out.shape(), (Shape{2, 4, 10}));
  const auto xv = x.to_vector<double>(), th = ec.tensors().theta_w.to_vector<double>(),
             ph = ec.tensors().phi_w.to_vector<double>();
  const auto id = idx.to_vector<int64_t>();
  std::vector<double> ref(80);
  for (int64_t b = 0; b < 2; ++b)
    for (int64_t o = 0; o < 4; ++o)
      for (int64_t i = 0; i < 10; ++i) {
        double best = -INFINITY;
        for (int64_t m = 0; m < 4; ++m) {
          const int64_t j = id[static_cast<size_t>((b * 10 + i) * 4 + m)];
          double v = 0;
          for (int64_t c = 0; c < 3; ++c) {
            const double xi = xv[static_cast<size_t>((b * 3 + c) * 10 + i)],
                         xj = xv[static_cast<size_t>((b * 3 + c) * 10 + j)];
            v += th[static_cast<size_t>(o * 3 + c)] * (xi - xj) + ph[static_cast<size_t>(o * 3 + c)] * xi;
          }
          best = std::max(best, mish_ref(v / std::sqrt(1.0 + 1e-5)));
        }
        ref[static_cast<size_t>((b * 4 + o) * 10 + i)] = best;
      }
  EXPECT_TRUE(test::all_close(out, from_vector(ref, {2, 4, 10}).to(DType::f32), 1e-4, 1e-5));
  std::set<std::string> keys;
  for (const auto& [k, v] : ec.state_dict()) keys.insert(k);
  for (const char* k :
       {"theta.weight", "phi.weight", "bn.weight", "bn.bias", "bn.running_mean", "bn.running_var"})
    EXPECT_TRUE(keys.count(k)) << k;
  EXPECT_EQ(ec.tensors().theta_w.shape(), (Shape{4, 3, 1, 1}));
}

TEST(KgEdgeConv, GradcheckF64) {
  Generator gen(6);
  EdgeConv ec(EdgeConv::Options{3, 2, 0.1}, gen);
  const EdgeConvTensors h = ec.tensors();
  const Tensor x_cl = as_leaf64(randn({2, 7, 3}, gen));  // (B, N, C), permuted inside: non-contiguous
  const Tensor idx = knn_feature_graph(x_cl.permute({0, 2, 1}), 3);
  const Tensor rm = as_leaf64(h.bn_running_mean, false), rv = as_leaf64(h.bn_running_var, false);
  std::vector<Tensor> in = {x_cl, as_leaf64(h.theta_w), as_leaf64(h.phi_w),
                            as_leaf64(randn({2}, gen, 1.0, 0.2)), as_leaf64(randn({2}, gen))};
  auto fn = [&](const std::vector<Tensor>& v) {
    return edge_conv_forward(v[0].permute({0, 2, 1}), idx,
                             EdgeConvTensors{v[1], v[2], v[3], v[4], rm.clone(), rv.clone()}, true, 0.1);
  };
  autograd::GradcheckOptions go;
  go.atol = 1e-5;
  EXPECT_TRUE(test::gradcheck_ok(fn, in, go));
}

TEST(KgEdgeConv, BadIndicesThrow) {
  Generator gen(7);
  EdgeConv ec(EdgeConv::Options{3, 2, 0.1}, gen);
  const Tensor x = randn({1, 3, 5}, gen);
  EXPECT_THROW(ec.forward(x, full({1, 5, 2}, 5.0, DType::i64)), Error);                  // index out of range
  EXPECT_THROW(ec.forward(x, zeros({1, 6, 2}, DType::i64)), Error);                      // M > N
  EXPECT_THROW(ec.forward(x, zeros({1, 5, 2}, DType::f32)), Error);                      // dtype
  EXPECT_THROW(ec.forward(randn({1, 4, 5}, gen), zeros({1, 5, 2}, DType::i64)), Error);  // channels
}

TEST(KgKeypointGraph, MatchesNaiveLoopAndPassesGradients) {
  Generator gen(8);
  KeypointGraphEmbedding emb(KeypointGraphEmbedding::Options{5}, gen);
  Tensor kp = randn({2, 3, 8, 3}, gen).set_requires_grad(true);
  Tensor mk = randn({2, 3, 8, 3}, gen).set_requires_grad(true);
  const Tensor out = emb.forward(kp, mk);
  ASSERT_EQ(out.shape(), (Shape{2, 5, 3}));
  const auto kv = kp.to_vector<double>(), mv = mk.to_vector<double>(), ov = out.to_vector<double>();
  const auto w = emb.state_dict().at("linear.weight").to_vector<double>();
  const auto bb = emb.state_dict().at("linear.bias").to_vector<double>();
  double worst = 0;
  for (int64_t b = 0; b < 2; ++b)
    for (int64_t n = 0; n < 3; ++n) {
      double v[8][6], c[6] = {0, 0, 0, 0, 0, 0};
      for (int i = 0; i < 8; ++i)
        for (int d = 0; d < 3; ++d) {
          v[i][d] = kv[static_cast<size_t>(((b * 3 + n) * 8 + i) * 3 + d)];
          v[i][d + 3] = mv[static_cast<size_t>(((b * 3 + n) * 8 + i) * 3 + d)];
        }
      for (int i = 0; i < 8; ++i)
        for (int d = 0; d < 6; ++d) c[d] += v[i][d] / 8;
      for (int o = 0; o < 5; ++o) {
        double best = -INFINITY;
        for (int i = 0; i < 8; ++i) {
          double s = bb[static_cast<size_t>(o)];
          for (int d = 0; d < 6; ++d)
            s += w[static_cast<size_t>(o * 12 + d)] * (v[i][d] - c[d]) +
                 w[static_cast<size_t>(o * 12 + 6 + d)] * v[i][d];
          best = std::max(best, mish_ref(s));
        }
        worst = std::max(worst, std::fabs(best - ov[static_cast<size_t>((b * 5 + o) * 3 + n)]));
      }
    }
  EXPECT_LT(worst, 1e-5);
  sum(out).backward();
  ASSERT_TRUE(kp.grad().defined());
  ASSERT_TRUE(mk.grad().defined());
  EXPECT_GT(sum(abs(kp.grad())).item(), 0.0);
  EXPECT_GT(sum(abs(mk.grad())).item(), 0.0);
  EXPECT_THROW(emb.forward(kp, randn({2, 3, 8, 2}, gen)), Error);
}

TEST(KgKeypointGraph, ModelKeypointsPerPoint) {
  Generator gen(9);
  const Tensor model = randn({4, 8, 3}, gen);
  const Tensor labels = from_vector(std::vector<int64_t>{0, 3, 2, 3, 1, 0}, {2, 3});
  const Tensor per = model_keypoints_per_point(model, labels);
  ASSERT_EQ(per.shape(), (Shape{2, 3, 8, 3}));
  EXPECT_TRUE(
      test::all_close(per.select(0, 1).select(0, 0).contiguous(), model.select(0, 3).contiguous(), 0, 0));
  EXPECT_TRUE(
      test::all_close(per.select(0, 0).select(0, 2).contiguous(), model.select(0, 2).contiguous(), 0, 0));
  EXPECT_THROW(model_keypoints_per_point(model, from_vector(std::vector<int64_t>{4}, {1, 1})), Error);
}

TEST(KgLocalGraph, ShapesNamesAndGradients) {
  Generator gen(10);
  LocalGraphEmbedding::Options o;
  o.in = 6;
  o.width = 8;
  o.layers = 2;
  o.k = 4;
  o.out = 12;
  LocalGraphEmbedding lg(o, gen);
  Tensor x = randn({2, 6, 40}, gen).set_requires_grad(true);
  const Tensor up = rand({2, 40, 1}, gen, 0.0, 9.99).to(DType::i64);  // into the first 40 / 4 = 10 points
  const Tensor out = lg.forward(x, up);
  ASSERT_EQ(out.shape(), (Shape{2, 12, 40}));
  sum(mul(out, randn(out.shape(), gen))).backward();
  ASSERT_TRUE(x.grad().defined());
  EXPECT_GT(sum(abs(x.grad())).item(), 0.0);
  std::set<std::string> names;
  for (const auto& [name, p] : lg.named_parameters()) {
    names.insert(name);
    ASSERT_TRUE(p.grad().defined()) << name;
    EXPECT_GT(sum(abs(p.grad())).item(), 0.0) << name;
  }
  for (const char* k : {"layers.0.dense.theta.weight", "layers.1.sparse.phi.weight", "layers.1.fuse.weight",
                        "layers.0.fuse_bn.weight", "mlp.weight", "mlp_bn.bias"})
    EXPECT_TRUE(names.count(k)) << k;
}

TEST(KgLocalGraph, BadInputsThrow) {
  Generator gen(11);
  LocalGraphEmbedding::Options o;
  o.in = 3;
  o.width = 4;
  o.layers = 1;
  o.k = 4;
  o.out = 4;
  LocalGraphEmbedding lg(o, gen);
  const Tensor x = randn({1, 3, 32}, gen);
  EXPECT_THROW(lg.forward(x, full({1, 32, 1}, 8.0, DType::i64)), Error);                   // index >= M = 8
  EXPECT_THROW(lg.forward(x, zeros({1, 31, 1}, DType::i64)), Error);                       // wrong N
  EXPECT_THROW(lg.forward(randn({1, 3, 12}, gen), zeros({1, 12, 1}, DType::i64)), Error);  // M = 3 < k
  EXPECT_THROW(lg.forward(randn({1, 2, 32}, gen), zeros({1, 32, 1}, DType::i64)), Error);  // channels
}

}  // namespace
}  // namespace kg::nn::kgpose

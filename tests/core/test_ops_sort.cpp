// argsort / sort / topk: values against naive loops, stability and NaN order, gradchecks, k-NN on points.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <numeric>

#include "core/ops.h"
#include "test_util.h"

namespace kg {
namespace {

using test::all_close;
using test::gradcheck_ok;
using test::leaf64;

TEST(OpsSort, ArgsortStableAndNanLast) {
  Tensor x = from_vector({3, 1, 2, 1, NAN, 0}, {6});
  EXPECT_EQ(argsort(x).to_vector<int64_t>(), (std::vector<int64_t>{5, 1, 3, 2, 0, 4}));
  EXPECT_EQ(argsort(x, 0, true).to_vector<int64_t>(), (std::vector<int64_t>{4, 0, 2, 1, 3, 5}));
  Generator g(8);
  Tensor y = randn({4, 9, 5}, g);
  for (int64_t dim = 0; dim < 3; ++dim) {
    ValuesIndices s = sort(y, dim);
    Tensor prev = s.values.narrow(dim, 0, y.size(dim) - 1), next = s.values.narrow(dim, 1, y.size(dim) - 1);
    EXPECT_EQ(sum(gt(prev, next).to(DType::f32)).item(), 0.0) << dim;  // ascending
    EXPECT_TRUE(all_close(s.values, gather(y, dim, s.indices), 0, 0));
    EXPECT_TRUE(all_close(sum(s.values, {dim}), sum(y, {dim}), 1e-5, 1e-5));  // a permutation
  }
  EXPECT_EQ(argsort(from_vector(std::vector<int64_t>{5, -1, 5, 0}, {4})).to_vector<int64_t>(),
            (std::vector<int64_t>{1, 3, 0, 2}));
}

Tensor floor_like(const Tensor& x) {
  std::vector<float> v = x.to_vector<float>();
  for (float& e : v) e = std::floor(e);
  return from_vector(v, x.shape());
}

TEST(OpsSort, TopkMatchesNaiveAndIsDifferentiable) {
  // k = 7 takes the streaming scan, k = 40 std::partial_sort; floored values make ties common.
  Generator g(9);
  Tensor d = rand({3, 50, 2}, g, 0.0, 1.0);
  Tensor dt = floor_like(rand({3, 50, 2}, g, 0.0, 5.0));
  for (const Tensor& data : {d, dt}) {
    for (int64_t k : {7, 40}) {
      for (bool largest : {true, false}) {
        ValuesIndices r = topk(data, k, 1, largest);
        ASSERT_EQ(r.indices.shape(), (Shape{3, k, 2}));
        for (int64_t a = 0; a < 3; ++a)
          for (int64_t c = 0; c < 2; ++c) {
            std::vector<float> col = data.select(0, a).select(1, c).to_vector<float>();
            std::vector<int64_t> order(50);
            std::iota(order.begin(), order.end(), 0);
            std::stable_sort(order.begin(), order.end(), [&](int64_t i, int64_t j) {
              return largest ? col[static_cast<size_t>(i)] > col[static_cast<size_t>(j)]
                             : col[static_cast<size_t>(i)] < col[static_cast<size_t>(j)];
            });
            order.resize(static_cast<size_t>(k));
            EXPECT_EQ(r.indices.select(0, a).select(1, c).to_vector<int64_t>(), order) << k << largest;
          }
      }
    }
  }
  // Ties: the lower index first; k = 0 and k = D.
  Tensor t = from_vector({1, 2, 2, 0, 2}, {5});
  EXPECT_EQ(topk(t, 3).indices.to_vector<int64_t>(), (std::vector<int64_t>{1, 2, 4}));
  EXPECT_EQ(topk(t, 2, 0, false).indices.to_vector<int64_t>(), (std::vector<int64_t>{3, 0}));
  EXPECT_EQ(topk(t, 0).values.numel(), 0);
  EXPECT_EQ(topk(t, 5).values.to_vector<float>(), (std::vector<float>{2, 2, 2, 1, 0}));
  Tensor n = from_vector({1.f, NAN, 3.f}, {3});  // NaN ranks as the largest value, as in PyTorch
  EXPECT_EQ(topk(n, 1).indices.item(), 1.0);
  EXPECT_EQ(topk(n, 2, 0, false).indices.to_vector<int64_t>(), (std::vector<int64_t>{0, 2}));
  EXPECT_THROW(topk(t, 6), Error);
  EXPECT_THROW(topk(t, -1), Error);
  EXPECT_THROW(topk(t, 1, 1), Error);
  Tensor a = leaf64({5, 4}, 10);
  EXPECT_TRUE(gradcheck_ok(
      [](const std::vector<Tensor>& v) { return topk(v[0].transpose(0, 1), 3, 1).values; }, {a}));
  EXPECT_TRUE(gradcheck_ok([](const std::vector<Tensor>& v) { return sort(v[0], 0, true).values; }, {a}));
}

TEST(OpsSort, TopkKnnOnPoints) {
  // k-NN use: squared distances (N, N), the k smallest per row; each point is its own nearest neighbour.
  Generator g(11);
  Tensor p = rand({64, 3}, g, 0.0, 1.0);
  Tensor diff = p.unsqueeze(1) - p.unsqueeze(0);
  Tensor d2 = sum(diff * diff, {2});
  ValuesIndices nn = topk(d2, 4, 1, false);
  const std::vector<int64_t> iv = nn.indices.to_vector<int64_t>();
  for (int64_t i = 0; i < 64; ++i) EXPECT_EQ(iv[static_cast<size_t>(i * 4)], i);
  EXPECT_EQ(sum(gt(nn.values.narrow(1, 0, 3), nn.values.narrow(1, 1, 3)).to(DType::f32)).item(), 0.0);
}

}  // namespace
}  // namespace kg

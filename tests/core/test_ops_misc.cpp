// cross, dropout / dropout2d, one_hot, argsort / sort / topk: values against hand-computed results and naive
// loops, gradchecks with non-contiguous inputs, train/eval behaviour, determinism with a seed, errors.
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

Tensor leaf64(const Shape& s, uint64_t seed, double lo = -2.0, double hi = 2.0) {
  Generator g(seed);
  return rand(s, g, lo, hi, DType::f64).set_requires_grad();
}

TEST(OpsMisc, CrossValuesAndBroadcast) {
  Tensor e1 = from_vector({1, 0, 0}, {3}), e2 = from_vector({0, 1, 0}, {3});
  EXPECT_EQ(cross(e1, e2).to_vector<float>(), (std::vector<float>{0, 0, 1}));
  EXPECT_EQ(cross(e2, e1).to_vector<float>(), (std::vector<float>{0, 0, -1}));
  Tensor a = from_vector({1, 2, 3, 4, 5, 6}, {2, 3}), b = from_vector({-1, 0.5f, 2}, {3});
  const std::vector<float> c = cross(a, b).to_vector<float>();
  EXPECT_EQ(c, (std::vector<float>{2 * 2 - 3 * 0.5f, 3 * -1 - 1 * 2, 1 * 0.5f - 2 * -1, 5 * 2 - 6 * 0.5f,
                                   6 * -1 - 4 * 2, 4 * 0.5f - 5 * -1}));
  // Along dim 0 of (3, N) equals along the last dim of the transpose.
  Tensor p = a.transpose(0, 1);  // (3, 2)
  EXPECT_TRUE(all_close(cross(p, b.unsqueeze(1), 0), cross(a, b).transpose(0, 1), 0, 0));
  EXPECT_THROW(cross(zeros({2, 4}), zeros({2, 4})), Error);
  EXPECT_THROW(cross(zeros({3}), zeros({3}, DType::f64)), Error);
  EXPECT_THROW(cross(zeros({3}, DType::i64), zeros({3}, DType::i64)), Error);
}

TEST(OpsMisc, CrossGradcheck) {
  Tensor a = leaf64({4, 3}, 1), b = leaf64({3, 4}, 2);
  EXPECT_TRUE(gradcheck_ok([](const std::vector<Tensor>& v) { return cross(v[0], v[1].transpose(0, 1), 1); },
                           {a, b}));
  EXPECT_TRUE(gradcheck_ok([](const std::vector<Tensor>& v) { return cross(v[0].transpose(0, 1), v[1], 0); },
                           {a, b}));
}

TEST(OpsMisc, DropoutTrainEvalAndScale) {
  Generator g(3);
  Tensor x = ones({200, 100}).set_requires_grad();
  Tensor y = dropout(x, 0.3, true, g);
  const std::vector<float> v = y.to_vector<float>();
  int64_t zeros_count = 0;
  for (float e : v) {
    EXPECT_TRUE(e == 0.f || std::fabs(e - 1.f / 0.7f) < 1e-6f) << e;
    zeros_count += e == 0.f;
  }
  const double frac = static_cast<double>(zeros_count) / static_cast<double>(v.size());
  EXPECT_NEAR(frac, 0.3, 0.02);  // 20000 draws: 5 sigma is about 0.016
  sum(y).backward();
  EXPECT_EQ(x.grad().to_vector<float>(), v);  // gradient = saved mask (x is all ones)
  Generator g1(5), g2(5);
  EXPECT_EQ(dropout(ones({50}), 0.5, true, g1).to_vector<float>(),
            dropout(ones({50}), 0.5, true, g2).to_vector<float>());
  Tensor z = randn({4, 4}, g);
  EXPECT_TRUE(dropout(z, 0.5, false, g).is_same(z));  // eval: identity
  EXPECT_TRUE(dropout(z, 0.0, true, g).is_same(z));
  EXPECT_EQ(sum(abs(dropout(z, 1.0, true, g))).item(), 0.0);
  EXPECT_THROW(dropout(z, 1.5, true, g), Error);
  EXPECT_THROW(dropout(z, -0.1, false, g), Error);
}

TEST(OpsMisc, Dropout2dZeroesWholeChannels) {
  Generator g(4);
  Tensor x = randn({4, 16, 5, 6}, g, 0.0, 1.0);
  Tensor y = dropout2d(x, 0.5, true, g);
  int dropped = 0;
  for (int64_t b = 0; b < 4; ++b)
    for (int64_t c = 0; c < 16; ++c) {
      Tensor yc = y.select(0, b).select(0, c), xc = x.select(0, b).select(0, c);
      if (sum(abs(yc)).item() == 0.0) {
        ++dropped;
      } else {
        EXPECT_TRUE(all_close(yc, mul(xc, 2.0), 1e-6, 0));
      }
    }
  EXPECT_GT(dropped, 10);
  EXPECT_LT(dropped, 54);
  EXPECT_THROW(dropout2d(zeros({5}), 0.5, true, g), Error);
  Tensor a = leaf64({3, 2, 4}, 6);
  Generator g1(7);
  Tensor mask_probe = dropout2d(ones({2, 3, 4}, DType::f64), 0.4, true, g1);
  EXPECT_TRUE(gradcheck_ok(
      [](const std::vector<Tensor>& v) {
        Generator gg(7);  // the same mask every evaluation
        return dropout2d(v[0].transpose(0, 1), 0.4, true, gg);
      },
      {a}));
  Generator g2(7);
  EXPECT_TRUE(all_close(dropout2d(a.detach().transpose(0, 1), 0.4, true, g2),
                        mul(a.detach().transpose(0, 1), mask_probe), 1e-12, 0));
}

TEST(OpsMisc, OneHot) {
  Tensor l = from_vector(std::vector<int64_t>{2, 0, 1, 2}, {2, 2});
  Tensor o = one_hot(l, 3);
  ASSERT_EQ(o.shape(), (Shape{2, 2, 3}));
  EXPECT_EQ(o.dtype(), DType::i64);
  EXPECT_EQ(o.to_vector<int64_t>(), (std::vector<int64_t>{0, 0, 1, 1, 0, 0, 0, 1, 0, 0, 0, 1}));
  EXPECT_EQ(one_hot(l).shape(), (Shape{2, 2, 3}));  // inferred: max + 1
  EXPECT_EQ(one_hot(l, 4, DType::f32).to_vector<float>()[2], 1.f);
  EXPECT_THROW(one_hot(l, 2), Error);
  EXPECT_THROW(one_hot(from_vector(std::vector<int64_t>{-1}, {1}), 3), Error);
  EXPECT_THROW(one_hot(zeros({2}), 3), Error);
  EXPECT_THROW(one_hot(zeros({0}, DType::i64)), Error);
}

TEST(OpsMisc, ArgsortStableAndNanLast) {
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

TEST(OpsMisc, TopkMatchesNaiveAndIsDifferentiable) {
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

TEST(OpsMisc, TopkKnnOnPoints) {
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

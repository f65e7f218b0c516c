// Shape ops and reductions: values and gradchecks (views, cat/stack/split, sum/mean over dims).
#include <gtest/gtest.h>

#include "core/ops.h"
#include "test_util.h"

namespace kg {
namespace {

using test::gradcheck_ok;
using test::normal_leaf64;

TEST(OpsShape, CatStackSplitValues) {
  Tensor a = from_vector({1, 2, 3, 4}, {2, 2}), b = from_vector({5, 6}, {2, 1});
  Tensor c = cat({a, b}, 1);
  EXPECT_EQ(c.shape(), (Shape{2, 3}));
  EXPECT_EQ(c.to_vector<float>(), (std::vector<float>{1, 2, 5, 3, 4, 6}));
  Tensor s = stack({a, a}, 0);
  EXPECT_EQ(s.shape(), (Shape{2, 2, 2}));
  auto parts = split(c, {2, 1}, 1);
  EXPECT_EQ(parts[1].to_vector<float>(), (std::vector<float>{5, 6}));
  EXPECT_EQ(chunk(arange(5), 2, 0).size(), 2u);
  EXPECT_THROW(cat({a, from_vector({1, 2, 3}, {3, 1})}, 1), Error);
  EXPECT_THROW(split(c, {1, 1}, 1), Error);
}

TEST(OpsShape, ViewGradchecks) {
  Tensor x = normal_leaf64({2, 3, 4}, 1), y = normal_leaf64({2, 2, 4}, 2);
  using V = const std::vector<Tensor>&;
  EXPECT_TRUE(gradcheck_ok([](V v) { return v[0].permute({2, 0, 1}).reshape({4, 6}); }, {x}));
  EXPECT_TRUE(gradcheck_ok([](V v) { return v[0].slice(1, 0, 3, 2).select(2, -1); }, {x}));
  EXPECT_TRUE(gradcheck_ok([](V v) { return v[0].unsqueeze(1).expand({2, 5, 3, 4}); }, {x}));
  EXPECT_TRUE(gradcheck_ok([](V v) { return cat({v[0], v[1]}, 1).transpose(0, 2); }, {x, y}));
  EXPECT_TRUE(gradcheck_ok([](V v) { return stack({v[0], v[0]}, 3); }, {x}));
  EXPECT_TRUE(gradcheck_ok([](V v) { return split(v[0], {1, 2}, 1)[1].flatten(); }, {x}));
}

TEST(OpsReduce, SumMeanValues) {
  Tensor x = from_vector({1, 2, 3, 4, 5, 6}, {2, 3});
  EXPECT_EQ(sum(x).item(), 21.0);
  EXPECT_EQ(sum(x, {0}).to_vector<float>(), (std::vector<float>{5, 7, 9}));
  EXPECT_EQ(sum(x, {1}, true).shape(), (Shape{2, 1}));
  EXPECT_EQ(sum(x, {-1}).to_vector<float>(), (std::vector<float>{6, 15}));
  EXPECT_EQ(mean(x, {0, 1}).item(), 3.5);
  EXPECT_EQ(sum(x.transpose(0, 1), {1}).to_vector<float>(), (std::vector<float>{5, 7, 9}));
  EXPECT_THROW(sum(x, {2}), Error);
  EXPECT_THROW(sum(x, {0, 0}), Error);
}

TEST(OpsReduce, SumMeanGradchecks) {
  Tensor x = normal_leaf64({3, 4, 2}, 3);
  using V = const std::vector<Tensor>&;
  EXPECT_TRUE(gradcheck_ok([](V v) { return sum(v[0], {0, 2}); }, {x}));
  EXPECT_TRUE(gradcheck_ok([](V v) { return sum(v[0].transpose(0, 1), {1}, true); }, {x}));
  EXPECT_TRUE(gradcheck_ok([](V v) { return mean(v[0], {1}); }, {x}));
  EXPECT_TRUE(gradcheck_ok([](V v) { return mean(v[0]); }, {x}));
}

TEST(OpsReduce, LongSumIsAccurate) {
  // 1e6 values of 0.1f: a naive float running sum drifts by ~1%; ours accumulates in double.
  Tensor x = full({1000000}, 0.1);
  EXPECT_NEAR(sum(x).item(), 100000.0 * 1.0000000149, 0.01);
}

}  // namespace
}  // namespace kg

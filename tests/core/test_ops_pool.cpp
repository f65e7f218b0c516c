// Pooling: hand-computed values (indices, padding, ceil_mode, divisors, adaptive bins), values against naive
// loops, gradchecks in f64 on non-contiguous inputs, errors.
#include <gtest/gtest.h>

#include <cmath>

#include "core/ops.h"
#include "test_util.h"

namespace kg {
namespace {

using test::all_close;
using test::gradcheck_ok;
using test::normal_leaf64;
using V = const std::vector<Tensor>&;

TEST(OpsPool, MaxPoolValuesAndIndices) {
  Tensor x = from_vector({1, 5, 2, 0,  //
                          3, 4, 8, 7,  //
                          0, 9, 1, 1,  //
                          6, 2, 1, 3},
                         {1, 1, 4, 4});
  PoolWithIndices r = max_pool2d_with_indices(x, pool2d(2));
  EXPECT_EQ(r.values.to_vector<float>(), (std::vector<float>{5, 8, 9, 3}));
  EXPECT_EQ(r.indices.to_vector<int64_t>(), (std::vector<int64_t>{1, 6, 9, 15}));
  // Padding 1, stride 2, kernel 3: the corner window sees x[0:2, 0:2].
  Tensor p = max_pool2d(x, pool2d(3, 2, 1));
  EXPECT_EQ(p.shape(), (Shape{1, 1, 2, 2}));
  EXPECT_EQ(p.to_vector<float>(), (std::vector<float>{5, 8, 9, 9}));
  // ceil_mode: 5 -> 3 windows of 2 with stride 2 (the last one half outside); floor gives 2.
  Tensor y = ones({1, 2, 5, 5});
  EXPECT_EQ(max_pool2d(y, pool2d(2)).shape(), (Shape{1, 2, 2, 2}));
  EXPECT_EQ(max_pool2d(y, pool2d(2, 2, 0, true)).shape(), (Shape{1, 2, 3, 3}));
  // 3-D input keeps its rank; NaN wins.
  Tensor n = from_vector({1.f, NAN, 2.f, 3.f}, {1, 2, 2});
  EXPECT_TRUE(std::isnan(max_pool2d(n, pool2d(2)).item()));
  EXPECT_EQ(max_pool2d(n, pool2d(2)).shape(), (Shape{1, 1, 1}));
}

TEST(OpsPool, MaxPoolGradientGoesToFirstMax) {
  Tensor x = from_vector({2, 2, 1, 2}, {1, 1, 2, 2}).set_requires_grad();
  sum(max_pool2d(x, pool2d(2))).backward();
  EXPECT_EQ(x.grad().to_vector<float>(), (std::vector<float>{1, 0, 0, 0}));
  // Overlapping windows accumulate.
  Tensor z = from_vector({0, 0, 0, 0, 9, 0, 0, 0, 0}, {1, 1, 3, 3}).set_requires_grad();
  sum(max_pool2d(z, pool2d(2, 1))).backward();
  EXPECT_EQ(z.grad().to_vector<float>()[4], 4.f);
}

TEST(OpsPool, AvgPoolDivisors) {
  Tensor x = from_vector({1, 2, 3, 4, 5, 6, 7, 8, 9}, {1, 1, 3, 3});
  Tensor inc = avg_pool2d(x, pool2d(3, 2, 1));  // corners: 4 real values over a 9-window
  ASSERT_EQ(inc.shape(), (Shape{1, 1, 2, 2}));
  EXPECT_FLOAT_EQ(inc.to_vector<float>()[0], (1 + 2 + 4 + 5) / 9.f);
  Pool2dOptions o = pool2d(3, 2, 1);
  o.count_include_pad = false;
  EXPECT_FLOAT_EQ(avg_pool2d(x, o).to_vector<float>()[0], (1 + 2 + 4 + 5) / 4.f);
  EXPECT_FLOAT_EQ(avg_pool2d(x, pool2d(2, 1)).to_vector<float>()[3], (5 + 6 + 8 + 9) / 4.f);
  // ceil_mode with include_pad: the last window is clipped to input + padding, so its divisor shrinks.
  Tensor y = from_vector({1, 2, 3, 4, 5}, {1, 1, 1, 5});
  Pool2dOptions c;
  c.kernel_h = 1;
  c.kernel_w = 2;
  c.ceil_mode = true;
  EXPECT_EQ(avg_pool2d(y, c).to_vector<float>(), (std::vector<float>{1.5f, 3.5f, 5.f}));
}

TEST(OpsPool, AdaptiveBins) {
  Generator g(1);
  Tensor x = randn({2, 3, 5, 7}, g);
  Tensor y = adaptive_avg_pool2d(x, 3, 2);
  ASSERT_EQ(y.shape(), (Shape{2, 3, 3, 2}));
  // H = 5, oh = 3: bins [0,2), [1,4), [3,5); W = 7, ow = 2: [0,4), [3,7).
  const int64_t hb[3][2] = {{0, 2}, {1, 4}, {3, 5}}, wb[2][2] = {{0, 4}, {3, 7}};
  for (int64_t i = 0; i < 3; ++i)
    for (int64_t j = 0; j < 2; ++j) {
      Tensor win = x.slice(2, hb[i][0], hb[i][1]).slice(3, wb[j][0], wb[j][1]);
      EXPECT_TRUE(all_close(y.slice(2, i, i + 1).slice(3, j, j + 1), mean(win, {2, 3}, true), 1e-5, 1e-6));
    }
  for (int64_t bins : {1, 2, 3, 6}) {  // PSP bins
    Tensor p = adaptive_avg_pool2d(x, bins, bins);
    EXPECT_EQ(p.shape(), (Shape{2, 3, bins, bins}));
  }
  EXPECT_TRUE(all_close(adaptive_avg_pool2d(x, 1, 1), mean(x, {2, 3}, true), 1e-5, 1e-6));
  EXPECT_TRUE(all_close(adaptive_avg_pool2d(x, 5, 7), x, 0, 0));
}

TEST(OpsPool, Gradchecks) {
  Tensor x = normal_leaf64({2, 2, 6, 5}, 1);
  EXPECT_TRUE(gradcheck_ok([](V t) { return max_pool2d(t[0].transpose(2, 3), pool2d(3, 2, 1)); }, {x}));
  EXPECT_TRUE(gradcheck_ok([](V t) { return max_pool2d(t[0], pool2d(2, 2, 0, true)); }, {x}));
  EXPECT_TRUE(gradcheck_ok([](V t) { return avg_pool2d(t[0].transpose(2, 3), pool2d(3, 2, 1)); }, {x}));
  Pool2dOptions o = pool2d(3, 2, 1, true);
  o.count_include_pad = false;
  EXPECT_TRUE(gradcheck_ok([o](V t) { return avg_pool2d(t[0], o); }, {x}));
  for (int64_t bins : {1, 2, 3, 4})
    EXPECT_TRUE(
        gradcheck_ok([bins](V t) { return adaptive_avg_pool2d(t[0].transpose(2, 3), bins, bins + 1); }, {x}));
}

TEST(OpsPool, Errors) {
  Tensor x = ones({1, 1, 4, 4});
  EXPECT_THROW(max_pool2d(ones({4, 4}), pool2d(2)), Error);
  EXPECT_THROW(max_pool2d(x, pool2d(3, 1, 2)), Error);  // pad > kernel / 2
  EXPECT_THROW(max_pool2d(x, pool2d(5)), Error);        // empty output
  EXPECT_THROW(avg_pool2d(x, pool2d(0)), Error);
  EXPECT_THROW(adaptive_avg_pool2d(x, 0, 2), Error);
  EXPECT_THROW(max_pool2d(ones({1, 1, 4, 4}, DType::i64), pool2d(2)), Error);
}

}  // namespace
}  // namespace kg

// dropout / dropout2d: train/eval behaviour, scaling, whole-channel masks, determinism with a seed,
// gradchecks.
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

TEST(OpsDropout, DropoutTrainEvalAndScale) {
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

TEST(OpsDropout, Dropout2dZeroesWholeChannels) {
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

}  // namespace
}  // namespace kg

// Bilinear / nearest resampling: hand-computed values for both alignments (incl. the clamp at the border),
// a naive formula check, gradchecks in f64 on non-contiguous inputs, errors.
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

TEST(OpsResample, BilinearHandValues) {
  Tensor row = from_vector({0, 1}, {1, 1, 1, 2});
  // align_corners=false: src = (i + 0.5) / 2 - 0.5, clamped at 0 below and at the last pixel above.
  EXPECT_EQ(upsample_bilinear2d(row, 1, 4, false).to_vector<float>(),
            (std::vector<float>{0, 0.25f, 0.75f, 1}));
  // align_corners=true: the end pixels map onto each other.
  Tensor r3 = upsample_bilinear2d(row, 1, 3, true);
  EXPECT_EQ(r3.to_vector<float>(), (std::vector<float>{0, 0.5f, 1}));
  Tensor sq = from_vector({0, 1, 2, 3}, {1, 1, 2, 2});
  EXPECT_FLOAT_EQ(upsample_bilinear2d(sq, 3, 3, true).to_vector<float>()[4], 1.5f);
  // Output size 1 with align_corners: index 0.
  EXPECT_EQ(upsample_bilinear2d(sq, 1, 1, true).item(), 0.0);
  // Same size: identity for both.
  Generator g(1);
  Tensor x = randn({2, 3, 5, 4}, g);
  EXPECT_TRUE(all_close(upsample_bilinear2d(x, 5, 4, false), x, 0, 1e-6));
  EXPECT_TRUE(all_close(upsample_bilinear2d(x, 5, 4, true), x, 0, 1e-6));
}

TEST(OpsResample, BilinearMatchesFormula) {
  Generator g(2);
  Tensor x = randn({1, 2, 4, 6}, g, 0, 1, DType::f64);
  for (bool ac : {false, true}) {
    const int64_t OH = 7, OW = 5;
    Tensor y = upsample_bilinear2d(x, OH, OW, ac);
    const std::vector<double> xd = x.to_vector<double>(), yd = y.to_vector<double>();
    auto src = [ac](int64_t i, int64_t in, int64_t out) {
      if (ac) return out > 1 ? i * double(in - 1) / double(out - 1) : 0.0;
      return std::max(0.0, (i + 0.5) * double(in) / double(out) - 0.5);
    };
    for (int64_t c = 0; c < 2; ++c)
      for (int64_t oh = 0; oh < OH; ++oh)
        for (int64_t ow = 0; ow < OW; ++ow) {
          const double sh = src(oh, 4, OH), sw = src(ow, 6, OW);
          const int64_t h0 = int64_t(sh), w0 = int64_t(sw), h1 = std::min<int64_t>(h0 + 1, 3),
                        w1 = std::min<int64_t>(w0 + 1, 5);
          const double lh = sh - h0, lw = sw - w0;
          auto at = [&](int64_t h, int64_t w) { return xd[(c * 4 + h) * 6 + w]; };
          const double e = (1 - lh) * ((1 - lw) * at(h0, w0) + lw * at(h0, w1)) +
                           lh * ((1 - lw) * at(h1, w0) + lw * at(h1, w1));
          EXPECT_NEAR(yd[(c * OH + oh) * OW + ow], e, 1e-12) << ac << " " << oh << " " << ow;
        }
  }
}

TEST(OpsResample, NearestLegacyRule) {
  Tensor x = from_vector({10, 20, 30}, {1, 1, 1, 3});
  // 3 -> 5: floor(i * 0.6) = 0, 0, 1, 1, 2.
  EXPECT_EQ(upsample_nearest2d(x, 1, 5).to_vector<float>(), (std::vector<float>{10, 10, 20, 20, 30}));
  // 3 -> 2 (downsampling): floor(i * 1.5) = 0, 1.
  EXPECT_EQ(upsample_nearest2d(x, 1, 2).to_vector<float>(), (std::vector<float>{10, 20}));
  Tensor y = from_vector({1, 2, 3, 4}, {1, 1, 2, 2});
  EXPECT_EQ(upsample_nearest2d(y, 4, 4).to_vector<float>(),
            (std::vector<float>{1, 1, 2, 2, 1, 1, 2, 2, 3, 3, 4, 4, 3, 3, 4, 4}));
  Tensor yr = y.clone().set_requires_grad();
  sum(upsample_nearest2d(yr, 4, 4)).backward();
  EXPECT_EQ(yr.grad().to_vector<float>(), (std::vector<float>{4, 4, 4, 4}));
}

TEST(OpsResample, Gradchecks) {
  Tensor x = normal_leaf64({2, 2, 4, 3}, 1);
  for (bool ac : {false, true}) {
    EXPECT_TRUE(gradcheck_ok([ac](V t) { return upsample_bilinear2d(t[0].transpose(2, 3), 7, 5, ac); }, {x}));
    EXPECT_TRUE(gradcheck_ok([ac](V t) { return upsample_bilinear2d(t[0], 2, 2, ac); }, {x}));  // downsample
  }
  EXPECT_TRUE(gradcheck_ok([](V t) { return upsample_nearest2d(t[0].transpose(2, 3), 5, 9); }, {x}));
  EXPECT_TRUE(gradcheck_ok([](V t) { return upsample_nearest2d(t[0], 3, 2); }, {x}));
}

TEST(OpsResample, Errors) {
  EXPECT_THROW(upsample_bilinear2d(ones({2, 3, 4}), 4, 4, false), Error);
  EXPECT_THROW(upsample_bilinear2d(ones({1, 1, 2, 2}), 0, 4, false), Error);
  EXPECT_THROW(upsample_nearest2d(ones({1, 1, 2, 2}), 2, -1), Error);
  EXPECT_THROW(upsample_nearest2d(ones({1, 1, 2, 2}, DType::i64), 4, 4), Error);
}

}  // namespace
}  // namespace kg

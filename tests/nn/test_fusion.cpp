// Fusion stage (design.md, facts.md §3.4): output shapes and parameter names, the pixel->point and
// point->pixel max-gathers against a naive loop over hand-made index tables, gradient flow to every parameter
// and both feature inputs, and kg::Error on bad index tables.
#include "nn/kgpose/fusion.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>
#include <string>
#include <vector>

#include "core/check.h"
#include "core/ops.h"

namespace kg::nn::kgpose {
namespace {

double abs_sum(const Tensor& t) {
  double s = 0;
  for (double v : t.to_vector<double>()) s += std::fabs(v);
  return s;
}

Tensor idx_tensor(const std::vector<int64_t>& v, const Shape& s) { return from_vector<int64_t>(v, s); }

// Random table (B, M, K) with values in [0, n).
Tensor random_table(int64_t B, int64_t M, int64_t K, int64_t n, Generator& gen) {
  std::vector<int64_t> v(static_cast<size_t>(B * M * K));
  for (auto& x : v) x = static_cast<int64_t>(gen.randint(static_cast<uint64_t>(n)));
  return idx_tensor(v, {B, M, K});
}

FusionStageOptions small_options() {
  FusionStageOptions o;
  o.rgb_channels = 8;
  o.point_channels = 6;
  o.rgbd_channels = 10;
  o.reduction = 2;  // several hidden MLP units, so no channel-gate ReLU is dead for every descriptor
  return o;
}

TEST(KgFusion, PixelToPointMaxMatchesNaiveLoop) {
  Generator gen(3);
  const int64_t B = 2, C = 3, H = 2, W = 3, N = 4, K = 3;
  const Tensor rgb = randn({B, C, H, W}, gen, 0.0, 1.0, DType::f64);
  // Hand-made: repeats, corners (0 and H·W-1), and a row with a single distinct pixel.
  const std::vector<int64_t> t = {0, 5, 2, 1, 1, 1, 3, 4, 0, 5, 5, 2, 2, 3, 4, 0, 0, 5, 1, 2, 3, 4, 4, 4};
  const Tensor idx = idx_tensor(t, {B, N, K});
  const Tensor out = pixel_to_point_max(rgb, idx);
  ASSERT_EQ(out.shape(), (Shape{B, C, N}));
  const auto x = rgb.to_vector<double>(), y = out.to_vector<double>();
  for (int64_t b = 0; b < B; ++b)
    for (int64_t c = 0; c < C; ++c)
      for (int64_t n = 0; n < N; ++n) {
        double m = -std::numeric_limits<double>::infinity();
        for (int64_t k = 0; k < K; ++k) {
          const int64_t p = t[static_cast<size_t>((b * N + n) * K + k)];
          const int64_t v = p / W, u = p % W;
          m = std::max(m, x[static_cast<size_t>(((b * C + c) * H + v) * W + u)]);
        }
        EXPECT_EQ(y[static_cast<size_t>((b * C + c) * N + n)], m) << b << " " << c << " " << n;
      }
}

TEST(KgFusion, PointToPixelMaxMatchesNaiveLoop) {
  Generator gen(4);
  const int64_t B = 2, C = 2, N = 5, H = 2, W = 2, K = 2;
  const Tensor pt = randn({B, C, N}, gen, 0.0, 1.0, DType::f64);
  const std::vector<int64_t> t = {0, 4, 3, 3, 1, 2, 4, 0, 2, 2, 0, 1, 4, 3, 1, 4};
  const Tensor idx = idx_tensor(t, {B, H * W, K});
  const Tensor out = point_to_pixel_max(pt, idx, H, W);
  ASSERT_EQ(out.shape(), (Shape{B, C, H, W}));
  const auto x = pt.to_vector<double>(), y = out.to_vector<double>();
  for (int64_t b = 0; b < B; ++b)
    for (int64_t c = 0; c < C; ++c)
      for (int64_t v = 0; v < H; ++v)
        for (int64_t u = 0; u < W; ++u) {
          double m = -std::numeric_limits<double>::infinity();
          for (int64_t k = 0; k < K; ++k) {
            const int64_t p = t[static_cast<size_t>((b * H * W + v * W + u) * K + k)];
            m = std::max(m, x[static_cast<size_t>((b * C + c) * N + p)]);
          }
          EXPECT_EQ(y[static_cast<size_t>(((b * C + c) * H + v) * W + u)], m)
              << b << " " << c << " " << v << " " << u;
        }
}

TEST(KgFusion, MaxGatherGradientGoesToTheMaximalNeighbour) {
  // rgb values 0..5 over one channel: the max of {1, 4} is pixel 4, of {5, 0} pixel 5.
  Tensor rgb = arange(6, DType::f64).reshape({1, 1, 2, 3}).set_requires_grad(true);
  const Tensor idx = idx_tensor({1, 4, 5, 0}, {1, 2, 2});
  sum(pixel_to_point_max(rgb, idx)).backward();
  EXPECT_EQ(rgb.grad().to_vector<double>(), (std::vector<double>{0, 0, 0, 0, 1, 1}));
}

TEST(KgFusion, ShapesAndNames) {
  Generator gen(1);
  FusionStage stage(small_options(), gen);
  const int64_t B = 2, H = 3, W = 4, N = 7;
  const Tensor rgb = randn({B, 8, H, W}, gen), pt = randn({B, 6, N}, gen);
  const FusionOutput out =
      stage.forward(rgb, pt, random_table(B, N, 5, H * W, gen), random_table(B, H * W, 1, N, gen));
  EXPECT_EQ(out.rgb.shape(), (Shape{B, 8, H, W}));
  EXPECT_EQ(out.pt.shape(), (Shape{B, 6, N}));
  EXPECT_EQ(out.rgbd.shape(), (Shape{B, 10, N}));

  std::set<std::string> keys;
  for (const auto& [k, v] : stage.state_dict()) keys.insert(k);
  for (const char* k : {"r2p_conv.weight", "r2p_bn.running_mean", "p2r_conv.weight", "p2r_bn.weight",
                        "rgb_att.conv.weight", "rgb_att.spatial_gate.conv.weight", "pt_att.conv.weight",
                        "rgbd_conv.weight", "rgbd_bn.num_batches_tracked"})
    EXPECT_TRUE(keys.count(k)) << k;
  EXPECT_EQ(stage.r2p_conv->weight.shape(), (Shape{6, 8, 1}));
  EXPECT_EQ(stage.p2r_conv->weight.shape(), (Shape{8, 6, 1}));
  EXPECT_EQ(stage.rgbd_conv->weight.shape(), (Shape{10, 14, 1}));
  EXPECT_EQ(stage.rgb_att->tensors().sa_w.shape(), (Shape{1, 2, 7, 7}));
  EXPECT_EQ(stage.pt_att->tensors().sa_w.shape(), (Shape{1, 2, 1}));
}

TEST(KgFusion, RgbdUsesNearestPixelColumn) {
  // rgbd = Mish(BN(conv(pt' ⊕ rgb' at r2p_idx[..., 0]))): recompute it (eval mode) with a hand-written
  // nearest-pixel list, so reading another column than 0 would fail.
  Generator gen(5);
  FusionStage stage(small_options(), gen);
  stage.eval();
  const int64_t B = 1, H = 2, W = 3, N = 4;
  const Tensor rgb = randn({B, 8, H, W}, gen), pt = randn({B, 6, N}, gen);
  const Tensor r2p = idx_tensor({5, 0, 1, 2, 3, 4, 0, 0, 0, 3, 1, 5}, {B, N, 3});
  const Tensor p2r = random_table(B, H * W, 2, N, gen);
  const FusionOutput out = stage.forward(rgb, pt, r2p, p2r);
  const Tensor nearest = idx_tensor({5, 2, 0, 3}, {B, N});
  const Tensor rgb_at = gather_points(out.rgb.reshape({B, 8, H * W}), nearest);
  const Tensor expect = mish((*stage.rgbd_bn)((*stage.rgbd_conv)(cat({out.pt, rgb_at}, 1))));
  const auto a = out.rgbd.to_vector<float>(), e = expect.to_vector<float>();
  ASSERT_EQ(a.size(), e.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_FLOAT_EQ(a[i], e[i]) << i;
}

TEST(KgFusion, GradientsReachEveryParameterAndBothInputs) {
  Generator gen(2);
  FusionStage stage(small_options(), gen);
  const int64_t B = 2, H = 4, W = 5, N = 9;
  Tensor rgb = randn({B, 8, H, W}, gen).set_requires_grad(true);
  Tensor pt = randn({B, 6, N}, gen).set_requires_grad(true);
  const FusionOutput out =
      stage.forward(rgb, pt, random_table(B, N, 4, H * W, gen), random_table(B, H * W, 2, N, gen));
  Tensor loss =
      add(add(sum(mul(out.rgb, randn(out.rgb.shape(), gen))), sum(mul(out.pt, randn(out.pt.shape(), gen)))),
          sum(mul(out.rgbd, randn(out.rgbd.shape(), gen))));
  loss.backward();
  ASSERT_TRUE(rgb.grad().defined());
  ASSERT_TRUE(pt.grad().defined());
  EXPECT_GT(abs_sum(rgb.grad()), 0.0);
  EXPECT_GT(abs_sum(pt.grad()), 0.0);
  for (const auto& [name, p] : stage.named_parameters()) {
    ASSERT_TRUE(p.grad().defined()) << name;
    EXPECT_GT(abs_sum(p.grad()), 0.0) << name;
  }
}

TEST(KgFusion, BadIndexTablesThrow) {
  Generator gen(6);
  FusionStage stage(small_options(), gen);
  const int64_t B = 1, H = 2, W = 2, N = 3;
  const Tensor rgb = randn({B, 8, H, W}, gen), pt = randn({B, 6, N}, gen);
  const Tensor r2p_ok = random_table(B, N, 2, H * W, gen), p2r_ok = random_table(B, H * W, 1, N, gen);
  EXPECT_NO_THROW(stage.forward(rgb, pt, r2p_ok, p2r_ok));

  const Tensor r2p_high = idx_tensor({0, 1, 2, 3, H * W, 0}, {B, N, 2});
  const Tensor r2p_neg = idx_tensor({0, 1, -1, 3, 2, 0}, {B, N, 2});
  const Tensor p2r_high = idx_tensor({0, 1, N, 2}, {B, H * W, 1});
  EXPECT_THROW(pixel_to_point_max(rgb, r2p_high), kg::Error);
  EXPECT_THROW(pixel_to_point_max(rgb, r2p_neg), kg::Error);
  EXPECT_THROW(point_to_pixel_max(pt, p2r_high, H, W), kg::Error);
  EXPECT_THROW(stage.forward(rgb, pt, r2p_high, p2r_ok), kg::Error);
  EXPECT_THROW(stage.forward(rgb, pt, r2p_neg, p2r_ok), kg::Error);
  EXPECT_THROW(stage.forward(rgb, pt, r2p_ok, p2r_high), kg::Error);
  // Wrong dtype, wrong row counts, wrong batch, empty K.
  EXPECT_THROW(stage.forward(rgb, pt, r2p_ok.to(DType::i32), p2r_ok), kg::Error);
  EXPECT_THROW(stage.forward(rgb, pt, r2p_ok, random_table(B, H * W + 1, 1, N, gen)), kg::Error);
  EXPECT_THROW(stage.forward(rgb, pt, random_table(B, N + 1, 2, H * W, gen), p2r_ok), kg::Error);
  EXPECT_THROW(stage.forward(rgb, pt, random_table(2, N, 2, H * W, gen), p2r_ok), kg::Error);
  EXPECT_THROW(point_to_pixel_max(pt, zeros({B, H * W, 0}, DType::i64), H, W), kg::Error);
  // Feature channels that do not match the options.
  EXPECT_THROW(stage.forward(randn({B, 7, H, W}, gen), pt, r2p_ok, p2r_ok), kg::Error);
  EXPECT_THROW(stage.forward(rgb, randn({B, 5, N}, gen), r2p_ok, p2r_ok), kg::Error);
}

}  // namespace
}  // namespace kg::nn::kgpose

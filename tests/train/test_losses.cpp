// Losses against hand-computed values, and gradcheck in f64 (non-contiguous inputs included).
#include <gtest/gtest.h>

#include <cmath>

#include "core/ops.h"
#include "core/random.h"
#include "model/config.h"
#include "test_util.h"
#include "train/losses.h"

namespace kg::train {
namespace {

Tensor f64(const std::vector<double>& v, const Shape& s) { return from_vector<double>(v, s); }
Tensor i64(const std::vector<int64_t>& v, const Shape& s) { return from_vector<int64_t>(v, s); }
Tensor leaf(Tensor t) {
  t.set_requires_grad(true);
  return t;
}

TEST(Losses, FocalHandComputed) {
  // logits (B=1, C=2, N=2): point 0 (0, 0) label 0 -> p = 1/2; point 1 (0, ln 3) label 1 -> p = 3/4.
  const Tensor logits = f64({0.0, 0.0, 0.0, std::log(3.0)}, {1, 2, 2});
  const Tensor labels = i64({0, 1}, {1, 2});
  const double want = (0.25 * std::log(2.0) + 0.0625 * -std::log(0.75)) / 2;
  EXPECT_NEAR(focal_loss(logits, labels).item(), want, 1e-12);
  // gamma = 0 is the cross entropy.
  EXPECT_NEAR(focal_loss(logits, labels, 0.0).item(), (std::log(2.0) - std::log(0.75)) / 2, 1e-12);
}

TEST(Losses, FocalClassBalanceHandComputed) {
  // Three points: labels 0, 1, 1 (class 0 once, class 1 twice); every logit 0 over C = 2 -> p = 1/2 each,
  // focal term f = 0.25 ln 2 at each point.
  const Tensor logits = zeros({1, 2, 3}, DType::f64);
  const Tensor labels = i64({0, 1, 1}, {1, 3});
  const double f = 0.25 * std::log(2.0);
  EXPECT_NEAR(focal_loss(logits, labels, 2.0, false, 0.0).item(), f, 1e-12);
  // q = 1: weights 1/1, 1/2, 1/2 scaled to mean 1 (x 3/2): 1.5, 0.75, 0.75 -> the same mean of equal terms.
  EXPECT_NEAR(focal_loss(logits, labels, 2.0, false, 1.0).item(), f, 1e-12);
  // Unequal terms: point 0 (label 0) has p = 3/4 (logits ln 3, 0), the others p = 1/2 as before.
  const Tensor l2 = f64({std::log(3.0), 0.0, 0.0, 0.0, 0.0, 0.0}, {1, 2, 3});
  const double f0 = 0.0625 * -std::log(0.75);
  EXPECT_NEAR(focal_loss(l2, labels, 2.0, false, 0.0).item(), (f0 + 2 * f) / 3, 1e-12);
  // q = 1: each class weighs alike: (1.5 f0 + 0.75 f + 0.75 f) / 3 = (f0 + f) / 2.
  EXPECT_NEAR(focal_loss(l2, labels, 2.0, false, 1.0).item(), (f0 + f) / 2, 1e-12);
  // q = 0.5: weights 1, 1/sqrt 2, 1/sqrt 2 scaled to mean 1.
  const double r = 1 / std::sqrt(2.0), sc = 3 / (1 + 2 * r);
  EXPECT_NEAR(focal_loss(l2, labels, 2.0, false, 0.5).item(), sc * (f0 + 2 * r * f) / 3, 1e-12);
  EXPECT_THROW(focal_loss(l2, labels, 2.0, false, -1.0), Error);
}

TEST(Losses, FocalGradcheckNonContiguous) {
  Generator g(3);
  Tensor x = leaf(randn({2, 5, 4}, g, 0, 1, DType::f64));  // (B, N, C), transposed to (B, C, N) below
  const Tensor labels = i64({0, 3, 1, 2, 3, 0, 0, 1, 2, 3}, {2, 5});
  EXPECT_TRUE(test::gradcheck_ok(
      [&](const std::vector<Tensor>& in) { return focal_loss(in[0].transpose(1, 2), labels); }, {x}));
  EXPECT_TRUE(test::gradcheck_ok(
      [&](const std::vector<Tensor>& in) { return focal_loss(in[0].transpose(1, 2), labels, 1.5); }, {x}));
  EXPECT_TRUE(test::gradcheck_ok(
      [&](const std::vector<Tensor>& in) {
        return focal_loss(in[0].transpose(1, 2), labels, 2.0, false, 0.7);
      },
      {x}));
}

TEST(Losses, FocalDetachedWeightGradient) {
  // FFB6D's variant: d/dz [-(1-p)^g log p] with (1-p)^g constant = -(1-p)^g (onehot - softmax) / (B N).
  Tensor z = leaf(f64({0.3, -0.2, 1.0}, {1, 3, 1}));
  focal_loss(z, i64({2}, {1, 1}), 2.0, true).backward();
  const double e0 = std::exp(0.3), e1 = std::exp(-0.2), e2 = std::exp(1.0), s = e0 + e1 + e2;
  const double p = e2 / s, w = (1 - p) * (1 - p);
  const auto gr = z.grad().to_vector<double>();
  EXPECT_NEAR(gr[0], w * e0 / s, 1e-12);
  EXPECT_NEAR(gr[1], w * e1 / s, 1e-12);
  EXPECT_NEAR(gr[2], -w * (1 - p), 1e-12);
}

TEST(Losses, FocalErrors) {
  const Tensor logits = zeros({1, 3, 2}, DType::f64);
  try {
    focal_loss(logits, i64({0, 3}, {1, 2}));
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("label 3 at (0, 1) is outside [0, 3)"), std::string::npos)
        << e.what();
  }
  EXPECT_THROW(focal_loss(logits, i64({0, 1, 2}, {1, 3})), Error);
  EXPECT_THROW(focal_loss(zeros({3, 2}, DType::f64), i64({0, 1}, {1, 2})), Error);
}

TEST(Losses, KeypointOffsetHandComputed) {
  // B=2, K=2, N=2; sample 0 has one foreground point (n=1), sample 1 none.
  const Tensor target = zeros({2, 2, 2, 3}, DType::f64);
  std::vector<double> p(24, 9.0);  // background entries are ignored however large
  // sample 0, point 1: keypoint 0 offset (1, -2, 0.5), keypoint 1 (0, 0, -1)
  p[0 * 12 + 0 * 6 + 1 * 3 + 0] = 1, p[0 * 12 + 0 * 6 + 1 * 3 + 1] = -2, p[0 * 12 + 0 * 6 + 1 * 3 + 2] = 0.5;
  p[0 * 12 + 1 * 6 + 1 * 3 + 0] = 0, p[0 * 12 + 1 * 6 + 1 * 3 + 1] = 0, p[0 * 12 + 1 * 6 + 1 * 3 + 2] = -1;
  const Tensor labels = i64({0, 5, 0, 0}, {2, 2});
  EXPECT_NEAR(keypoint_offset_loss(f64(p, {2, 2, 2, 3}), target, labels).item(), (3.5 + 1.0) / (1 + 1e-3),
              1e-12);
}

TEST(Losses, KeypointOffsetGradcheck) {
  Generator g(5);
  Tensor pred = leaf(randn({2, 3, 4, 3}, g, 0, 1, DType::f64));
  const Tensor target = randn({2, 4, 3, 3}, g, 0, 1, DType::f64);  // (B, N, K, 3): the data layout
  const Tensor labels = i64({1, 0, 2, 2, 0, 3, 3, 0}, {2, 4});
  EXPECT_TRUE(test::gradcheck_ok(
      [&](const std::vector<Tensor>& in) {
        return keypoint_offset_loss(in[0], target.permute({0, 2, 1, 3}), labels);
      },
      {pred}));
}

TEST(Losses, KeypointGeometryHandComputed) {
  // One point, K = 3. Offsets o_k; kp_i - kp_j = o_j - o_i.
  const Tensor pred = f64({0, 0, 0, 1, 0, 0, 0, 1, 0}, {1, 3, 1, 3});
  const Tensor target = f64({0, 0, 0, 2, 0, 0, 0, 0, 3}, {1, 3, 1, 3});
  // pairs: (0,1) parallel -> 0; (0,2) orthogonal -> 1; (1,2) cos = 2 / (sqrt 2 sqrt 13).
  const double want = (0.0 + 1.0 + (1.0 - 2.0 / (std::sqrt(2.0) * std::sqrt(13.0)))) / (1 + 1e-3);
  EXPECT_NEAR(keypoint_geometry_loss(pred, target, i64({4}, {1, 1})).item(), want, 1e-12);
  EXPECT_NEAR(keypoint_geometry_loss(pred, target, i64({0}, {1, 1})).item(), 0.0, 1e-15);  // background only
  EXPECT_NEAR(keypoint_geometry_loss(target, target, i64({4}, {1, 1})).item(), 0.0, 1e-12);
}

TEST(Losses, KeypointGeometryMatchesNaiveLoop) {
  Generator g(21);
  const int64_t B = 2, K = 4, N = 5;
  const Tensor pred = randn({B, K, N, 3}, g, 0, 1, DType::f64),
               target = randn({B, K, N, 3}, g, 0, 1, DType::f64);
  const std::vector<int64_t> lab = {1, 0, 2, 2, 0, 0, 0, 3, 0, 0};  // 3 and 1 foreground points
  const auto pv = pred.to_vector<double>(), tv = target.to_vector<double>();
  auto at = [&](const std::vector<double>& v, int64_t b, int64_t k, int64_t n, int64_t c) {
    return v[((b * K + k) * N + n) * 3 + c];
  };
  double want = 0;
  for (int64_t b = 0; b < B; ++b) {
    int64_t cnt = 0;
    double s = 0;
    for (int64_t n = 0; n < N; ++n) {
      if (lab[b * N + n] == 0) continue;
      ++cnt;
      for (int64_t i = 0; i < K; ++i)
        for (int64_t j = i + 1; j < K; ++j) {
          double dot = 0, na = 0, nb = 0;
          for (int64_t c = 0; c < 3; ++c) {
            const double a = at(pv, b, i, n, c) - at(pv, b, j, n, c),
                         t = at(tv, b, i, n, c) - at(tv, b, j, n, c);
            dot += a * t, na += a * a, nb += t * t;
          }
          s += 1 - dot / (std::sqrt(na) * std::sqrt(nb));
        }
    }
    want += s / (cnt + 1e-3);
  }
  EXPECT_NEAR(keypoint_geometry_loss(pred, target, i64(lab, {B, N})).item(), want, 1e-10);
}

TEST(Losses, KeypointGeometryGradcheck) {
  Generator g(6);
  Tensor pred = leaf(randn({2, 4, 3, 3}, g, 0, 1, DType::f64));
  const Tensor target = randn({2, 4, 3, 3}, g, 0, 1, DType::f64);
  const Tensor labels = i64({1, 0, 2, 3, 3, 0}, {2, 3});
  EXPECT_TRUE(test::gradcheck_ok(
      [&](const std::vector<Tensor>& in) { return keypoint_geometry_loss(in[0], target, labels); }, {pred}));
  // Non-contiguous pred.
  Tensor pred_nkc = leaf(randn({2, 3, 4, 3}, g, 0, 1, DType::f64));
  EXPECT_TRUE(test::gradcheck_ok(
      [&](const std::vector<Tensor>& in) {
        return keypoint_geometry_loss(in[0].permute({0, 2, 1, 3}), target, labels);
      },
      {pred_nkc}));
}

TEST(Losses, TranslationHandComputedAndGradcheck) {
  const Tensor pred = f64({1, 2, 3, 0.5, 0.5, 0.5}, {1, 2, 3});
  const Tensor target = f64({1, 1, 1, 0, 0, 0}, {1, 2, 3});
  EXPECT_NEAR(translation_loss(pred, target, i64({2, 2}, {1, 2})).item(), (3.0 + 1.5) / (2 + 1e-3), 1e-12);
  EXPECT_NEAR(translation_loss(pred, target, i64({2, 0}, {1, 2})).item(), 3.0 / (1 + 1e-3), 1e-12);
  Generator g(8);
  Tensor x = leaf(randn({2, 3, 5}, g, 0, 1, DType::f64));  // (B, 3, N), transposed below
  const Tensor t = randn({2, 5, 3}, g, 0, 1, DType::f64);
  const Tensor labels = i64({1, 1, 0, 2, 0, 0, 3, 3, 3, 0}, {2, 5});
  EXPECT_TRUE(test::gradcheck_ok(
      [&](const std::vector<Tensor>& in) { return translation_loss(in[0].transpose(1, 2), t, labels); },
      {x}));
}

// Rotation by angle a about z.
std::vector<double> rot_z(double a) {
  return {std::cos(a), -std::sin(a), 0, std::sin(a), std::cos(a), 0, 0, 0, 1};
}

TEST(Losses, RotationAddAndAddsHandComputed) {
  const double pi = std::acos(-1.0);
  std::vector<double> rp = rot_z(pi / 2), r2 = rot_z(pi);
  rp.insert(rp.end(), r2.begin(), r2.end());
  const Tensor R_pred = f64(rp, {2, 3, 3});
  const Tensor eye = f64({1, 0, 0, 0, 1, 0, 0, 0, 1}, {1, 3, 3});
  const Tensor R_gt = cat({eye, eye}, 0);
  // object 0: (1,0,0), (0,1,0); object 1 (symmetric under the half turn): (1,0,0), (-1,0,0)
  const Tensor pts = f64({1, 0, 0, 0, 1, 0, 1, 0, 0, -1, 0, 0}, {2, 2, 3});
  const auto add = add_rotation_distance(R_pred, R_gt, pts).to_vector<double>();
  EXPECT_NEAR(add[0], std::sqrt(2.0), 1e-12);
  EXPECT_NEAR(add[1], 2.0, 1e-12);
  const auto adds = adds_rotation_distance(R_pred, R_gt, pts).to_vector<double>();
  EXPECT_NEAR(adds[0], std::sqrt(2.0) / 2, 1e-12);  // gt (0,1,0) finds pred (0,1,0)
  EXPECT_NEAR(adds[1], 0.0, 1e-12);
  EXPECT_NEAR(rotation_loss(R_pred, R_gt, pts, {false, true}).item(), std::sqrt(2.0) / 2, 1e-12);
  EXPECT_NEAR(rotation_loss(R_pred, R_gt, pts, {true, false}).item(), (std::sqrt(2.0) / 2 + 2.0) / 2, 1e-12);
  EXPECT_EQ(rotation_loss(zeros({0, 3, 3}, DType::f64), zeros({0, 3, 3}, DType::f64),
                          zeros({0, 4, 3}, DType::f64), {})
                .item(),
            0.0);
  EXPECT_THROW(rotation_loss(R_pred, R_gt, pts, {true}), Error);
  EXPECT_EQ(symmetric_flags(i64({13, 1, 21}, {3}), {13, 16, 19, 20, 21}),
            (std::vector<bool>{true, false, true}));
}

TEST(Losses, RotationGradcheck) {
  Generator g(9);
  Tensor R = leaf(randn({3, 3, 3}, g, 0, 1, DType::f64));
  const Tensor R_gt = randn({3, 3, 3}, g, 0, 1, DType::f64);
  const Tensor pts = randn({3, 6, 3}, g, 0, 0.1, DType::f64);
  EXPECT_TRUE(test::gradcheck_ok(
      [&](const std::vector<Tensor>& in) {
        return rotation_loss(in[0].transpose(1, 2), R_gt, pts, {true, false, true});
      },
      {R}));
}

TEST(Losses, CombinedTotalUsesWeights) {
  Generator g(11);
  LossInputs in;
  in.seg_logits = randn({2, 4, 6}, g, 0, 1, DType::f64);
  in.labels = i64({0, 1, 1, 2, 0, 3, 3, 3, 0, 0, 1, 2}, {2, 6});
  in.kp_offsets_pred = randn({2, 3, 6, 3}, g, 0, 1, DType::f64);
  in.kp_offsets_target = randn({2, 3, 6, 3}, g, 0, 1, DType::f64);
  in.t_pred = randn({2, 6, 3}, g, 0, 1, DType::f64);
  in.t_target = randn({2, 6, 3}, g, 0, 1, DType::f64);
  in.R_pred = randn({2, 3, 3}, g, 0, 1, DType::f64);
  in.R_gt = randn({2, 3, 3}, g, 0, 1, DType::f64);
  in.model_points = randn({2, 5, 3}, g, 0, 1, DType::f64);
  in.symmetric = {false, true};
  model::TrainConfig tc;
  const LossWeights w = loss_weights(tc, 0);
  EXPECT_EQ(w.delta, 0.01);
  const LossTerms r = compute_losses(in, w);
  const auto v = r.values();
  EXPECT_NEAR(v.at("total"),
              2 * v.at("seg") + v.at("kp") + v.at("geom") + 0.01 * (v.at("rot") + 2 * v.at("t")), 1e-12);
  EXPECT_NEAR(v.at("seg"), focal_loss(in.seg_logits, in.labels).item(), 0);
  EXPECT_EQ(r.first_non_finite(), "");
  const LossTerms late = compute_losses(in, loss_weights(tc, 30));
  EXPECT_NEAR(late.total.item(), 2 * v.at("seg") + v.at("kp") + v.at("geom") + (v.at("rot") + 2 * v.at("t")),
              1e-12);
  in.t_pred = full({2, 6, 3}, std::nan(""), DType::f64);
  EXPECT_EQ(compute_losses(in, w).first_non_finite(), "t");
}

TEST(Losses, ATermOfWeightZeroIsLoggedButHasNoGraph) {
  Generator g(13);
  LossInputs in;
  in.seg_logits = randn({1, 3, 4}, g, 0, 1, DType::f64).set_requires_grad(true);
  in.labels = i64({0, 1, 2, 1}, {1, 4});
  in.kp_offsets_pred = randn({1, 2, 4, 3}, g, 0, 1, DType::f64).set_requires_grad(true);
  in.kp_offsets_target = randn({1, 2, 4, 3}, g, 0, 1, DType::f64);
  in.t_pred = randn({1, 4, 3}, g, 0, 1, DType::f64).set_requires_grad(true);
  in.t_target = randn({1, 4, 3}, g, 0, 1, DType::f64);
  in.R_pred = randn({1, 3, 3}, g, 0, 1, DType::f64).set_requires_grad(true);
  in.R_gt = randn({1, 3, 3}, g, 0, 1, DType::f64);
  in.model_points = randn({1, 5, 3}, g, 0, 1, DType::f64);
  in.symmetric = {false};
  LossWeights w;
  const LossTerms on = compute_losses(in, w);
  EXPECT_TRUE(on.kp.requires_grad() && on.geom.requires_grad());
  w.beta = 0;
  w.gamma = 0;
  const LossTerms off = compute_losses(in, w);
  EXPECT_FALSE(off.kp.requires_grad());
  EXPECT_FALSE(off.geom.requires_grad());
  EXPECT_DOUBLE_EQ(off.kp.item(), on.kp.item());  // the same value for the log
  EXPECT_DOUBLE_EQ(off.geom.item(), on.geom.item());
  EXPECT_TRUE(off.total.requires_grad());
  off.total.backward();
  EXPECT_FALSE(in.kp_offsets_pred.grad().defined());  // nothing reached the offsets
  EXPECT_TRUE(in.seg_logits.grad().defined());
  EXPECT_TRUE(in.R_pred.grad().defined());  // delta > 0
  // With delta = 0 the pose term too.
  w.delta = 0;
  const LossTerms no_pose = compute_losses(in, w);
  EXPECT_FALSE(no_pose.rot.requires_grad() || no_pose.t.requires_grad());
  EXPECT_DOUBLE_EQ(no_pose.rot.item(), on.rot.item());
  EXPECT_NEAR(no_pose.total.item(), w.alpha * on.seg.item(), 1e-12);
}

TEST(Losses, F32Path) {
  Generator g(12);
  const Tensor logits = randn({1, 3, 8}, g);
  const Tensor labels = i64({0, 1, 2, 0, 1, 2, 0, 1}, {1, 8});
  const double a = focal_loss(logits, labels).item();
  const double b = focal_loss(logits.to(DType::f64), labels).item();
  EXPECT_NEAR(a, b, 1e-6);
}

}  // namespace
}  // namespace kg::train

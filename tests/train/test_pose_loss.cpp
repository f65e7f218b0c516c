// Batch loss assembly (train/pose_loss.h) on small hand-made outputs and targets: perfect predictions, the
// candidate that receives the gradient, skipped slots, the symmetric flags, the delta schedule and the
// model-point table.
#include <gtest/gtest.h>

#include <cmath>
#include <set>
#include <tuple>

#include "core/ops.h"
#include "core/random.h"
#include "nn/kgpose/heads.h"
#include "test_util.h"
#include "train/pose_loss.h"

namespace kg::train {
namespace {

constexpr int64_t B = 2, N = 6, C = 4, K = 2, I = 2, P = 5;

// Rotation by `angle` about the unit axis (x, y, z) (Rodrigues), row-major.
std::array<double, 9> rotation(double x, double y, double z, double angle) {
  const double n = std::sqrt(x * x + y * y + z * z);
  x /= n, y /= n, z /= n;
  const double c = std::cos(angle), s = std::sin(angle), v = 1 - c;
  return {c + x * x * v,     x * y * v - z * s, x * z * v + y * s, y * x * v + z * s, c + y * y * v,
          y * z * v - x * s, z * x * v - y * s, z * y * v + x * s, c + z * z * v};
}

// Sample 0: points 0-2 class 1, 3-4 class 2, 5 background; slots (1, 2).
// Sample 1: points 0-1 class 3, rest background; slots (3, 2): class 2 has no point there, so it is skipped.
struct Fixture {
  std::vector<int64_t> labels = {1, 1, 1, 2, 2, 0, 3, 3, 0, 0, 0, 0};
  std::vector<int64_t> cls = {1, 2, 3, 2};
  std::array<std::array<double, 9>, 4> R = {rotation(0, 0, 1, 0.4), rotation(1, 1, 0, 1.2),
                                            rotation(1, 0, 1, -0.8), rotation(0, 1, 0, 2.0)};
  std::array<std::array<double, 3>, 4> t = {
      {{0.1, 0.0, 0.8}, {-0.1, 0.05, 0.9}, {0.0, 0.1, 1.0}, {0.2, 0.2, 1.2}}};
  ModelPointTable table{P, 11};

  Fixture() {
    Generator g(5);
    for (int c = 1; c < C; ++c) {
      data::Points3 pts(40, 3);
      for (int i = 0; i < 40; ++i)
        for (int k = 0; k < 3; ++k) pts(i, k) = g.uniform(-0.05, 0.05) * (k + c);
      table.add(c, pts);
    }
  }

  // The slot (b, i) of each point, -1 for background.
  int64_t slot_of(int64_t b, int64_t n) const {
    const int64_t l = labels[b * N + n];
    if (l == 0) return -1;
    for (int64_t i = 0; i < I; ++i)
      if (cls[b * I + i] == l) return b * I + i;
    return -1;
  }

  model::BatchTargets targets() const {
    model::BatchTargets tg;
    tg.labels = from_vector<int64_t>(labels, {B, N});
    tg.cls_ids = from_vector<int64_t>(cls, {B, I});
    std::vector<float> RTs(B * I * 12), pR(B * N * 9, 0.f), pt(B * N * 3, 0.f);
    for (int64_t s = 0; s < B * I; ++s)
      for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) RTs[s * 12 + r * 4 + c] = static_cast<float>(R[s][r * 3 + c]);
        RTs[s * 12 + r * 4 + 3] = static_cast<float>(t[s][r]);
      }
    for (int64_t b = 0; b < B; ++b)
      for (int64_t n = 0; n < N; ++n) {
        const int64_t s = slot_of(b, n);
        if (s < 0) continue;
        for (int k = 0; k < 9; ++k) pR[(b * N + n) * 9 + k] = static_cast<float>(R[s][k]);
        for (int k = 0; k < 3; ++k) pt[(b * N + n) * 3 + k] = static_cast<float>(t[s][k]);
      }
    tg.RTs = from_vector<float>(RTs, {B, I, 3, 4});
    tg.point_R = from_vector<float>(pR, {B, N, 3, 3});
    tg.point_t = from_vector<float>(pt, {B, N, 3});
    Generator g(9);
    tg.kp_offsets = randn({B, K, N, 3}, g, 0, 0.05);
    std::vector<int64_t> inst(B * N);
    for (int64_t b = 0; b < B; ++b)
      for (int64_t n = 0; n < N; ++n) inst[b * N + n] = slot_of(b, n) < 0 ? -1 : slot_of(b, n) - b * I;
    tg.inst_idx = from_vector<int64_t>(inst, {B, N});
    return tg;
  }

  // Outputs whose every candidate equals its object's ground truth (background: identity at the origin), plus
  // `noise` on each candidate.
  nn::kgpose::KGposeOutputs outputs(const model::BatchTargets& tg, double noise) const {
    Generator g(21);
    nn::kgpose::KGposeOutputs out;
    out.seg_logits = randn({B, C, N}, g);
    out.kp_offsets = tg.kp_offsets.clone();
    std::vector<float> R_all = tg.point_R.to_vector<float>(), t_all = tg.point_t.to_vector<float>();
    for (int64_t p = 0; p < B * N; ++p) {
      if (labels[p] == 0)
        for (int k = 0; k < 3; ++k) R_all[p * 9 + k * 4] = 1.f;
      for (int k = 0; k < 9; ++k) R_all[p * 9 + k] += static_cast<float>(noise * g.normal());
      for (int k = 0; k < 3; ++k) t_all[p * 3 + k] += static_cast<float>(noise * g.normal());
    }
    out.R = from_vector<float>(R_all, {B, N, 3, 3});
    out.t = from_vector<float>(t_all, {B, N, 3});
    out.R.set_requires_grad(true);
    out.t.set_requires_grad(true);
    out.pose_labels = tg.labels;
    return out;
  }
};

TEST(PoseLoss, PerfectPredictionsGiveZeroPoseLosses) {
  Fixture f;
  const model::BatchTargets tg = f.targets();
  const auto out = f.outputs(tg, 0.0);
  model::Config cfg;
  cfg.model.n_classes = C;
  cfg.data.symmetric_ids = {2};
  const LossTerms terms = pose_losses(out, tg, f.table, cfg, 0);
  EXPECT_EQ(terms.rot.item(), 0.0);
  EXPECT_EQ(terms.t.item(), 0.0);
  EXPECT_EQ(terms.kp.item(), 0.0);
  EXPECT_NEAR(terms.geom.item(), 0.0, 1e-5);
  EXPECT_GT(terms.seg.item(), 0.0);  // random logits
  EXPECT_NEAR(terms.total.item(), cfg.train.alpha * terms.seg.item() + cfg.train.gamma * terms.geom.item(),
              1e-5);
}

TEST(PoseLoss, SlotsSymmetryAndTargets) {
  Fixture f;
  const model::BatchTargets tg = f.targets();
  const auto out = f.outputs(tg, 0.01);
  const LossInputs in = make_loss_inputs(out, tg, f.table, {2});
  // Slots (0,0) class 1, (0,1) class 2, (1,0) class 3; (1,1) class 2 has no labelled point.
  ASSERT_EQ(in.R_pred.shape(), (Shape{3, 3, 3}));
  ASSERT_EQ(in.model_points.shape(), (Shape{3, P, 3}));
  EXPECT_EQ(in.symmetric, (std::vector<bool>{false, true, false}));
  EXPECT_TRUE(test::all_close(in.model_points.select(0, 1), f.table.points(2), 0, 0));
  EXPECT_TRUE(test::all_close(in.R_gt.select(0, 2), tg.RTs.select(0, 1).select(0, 0).slice(1, 0, 3), 0, 0));
  EXPECT_TRUE(in.t_target.is_same(tg.point_t) || test::all_close(in.t_target, tg.point_t, 0, 0));
  EXPECT_TRUE(in.t_pred.is_same(out.t));
}

TEST(PoseLoss, GradientReachesOnlyTheChosenCandidates) {
  Fixture f;
  const model::BatchTargets tg = f.targets();
  const auto out = f.outputs(tg, 0.02);
  const LossInputs in = make_loss_inputs(out, tg, f.table, {2});
  const Tensor rot = rotation_loss(in.R_pred, in.R_gt, in.model_points, in.symmetric);
  EXPECT_GT(rot.item(), 0.0);
  rot.backward();
  const Tensor g = out.R.grad();
  ASSERT_TRUE(g.defined());
  std::set<int64_t> chosen;
  for (auto [b, c] : {std::pair<int64_t, int64_t>{0, 1}, {0, 2}, {1, 3}}) {
    const auto pose = nn::kgpose::select_object_pose(out.R, out.t, tg.labels, b, c);
    chosen.insert(b * N + pose.rotation_index);
  }
  const std::vector<float> gv = g.to_vector<float>();
  for (int64_t p = 0; p < B * N; ++p) {
    double s = 0;
    for (int k = 0; k < 9; ++k) s += std::fabs(gv[p * 9 + k]);
    if (chosen.count(p))
      EXPECT_GT(s, 0.0) << "chosen candidate " << p << " got no gradient";
    else
      EXPECT_EQ(s, 0.0) << "candidate " << p << " was not chosen but got a gradient";
  }
}

// train.rot_candidates = 3: each object's selected row, then up to 2 more of its points (evenly spaced over
// the points other than the selected one), all with the object's ground truth; the gradient reaches exactly
// those.
TEST(PoseLoss, ExtraRotationCandidatesAddRowsAndGradients) {
  Fixture f;
  const model::BatchTargets tg = f.targets();
  const auto out = f.outputs(tg, 0.02);
  const LossInputs in = make_loss_inputs(out, tg, f.table, {2}, 3);
  // Class 1 has 3 points (1 + 2 rows), class 2 has 2 (1 + 1), class 3 has 2 (1 + 1).
  ASSERT_EQ(in.R_pred.shape(), (Shape{7, 3, 3}));
  EXPECT_EQ(in.symmetric, (std::vector<bool>{false, false, false, true, true, false, false}));
  std::set<int64_t> expected;
  int64_t row = 0;
  for (auto [b, c, slot] : {std::tuple<int64_t, int64_t, int64_t>{0, 1, 0}, {0, 2, 1}, {1, 3, 0}}) {
    const auto pose = nn::kgpose::select_object_pose(out.R, out.t, tg.labels, b, c);
    std::vector<int64_t> points = {pose.rotation_index};
    for (int64_t n = 0; n < N; ++n)
      if (f.labels[b * N + n] == c && n != pose.rotation_index) points.push_back(n);
    for (int64_t n : points) {
      expected.insert(b * N + n);
      EXPECT_TRUE(test::all_close(in.R_pred.select(0, row), out.R.select(0, b).select(0, n), 0, 0))
          << "row " << row;
      EXPECT_TRUE(
          test::all_close(in.R_gt.select(0, row), tg.RTs.select(0, b).select(0, slot).slice(1, 0, 3), 0, 0));
      ++row;
    }
  }
  EXPECT_EQ(row, 7);
  rotation_loss(in.R_pred, in.R_gt, in.model_points, in.symmetric).backward();
  const std::vector<float> gv = out.R.grad().to_vector<float>();
  for (int64_t p = 0; p < B * N; ++p) {
    double s = 0;
    for (int k = 0; k < 9; ++k) s += std::fabs(gv[p * 9 + k]);
    EXPECT_EQ(s > 0.0, expected.count(p) > 0) << "candidate " << p;
  }
  // The default is the paper's one row per object.
  EXPECT_EQ(make_loss_inputs(out, tg, f.table, {2}).R_pred.size(0), 3);
  EXPECT_NE(test::error_message([&] { make_loss_inputs(out, tg, f.table, {2}, 0); }).find("rot_candidates"),
            std::string::npos);
}

TEST(PoseLoss, DeltaScheduleWeighsThePoseTerms) {
  Fixture f;
  const model::BatchTargets tg = f.targets();
  const auto out = f.outputs(tg, 0.05);
  model::Config cfg;
  cfg.model.n_classes = C;
  cfg.train.epochs = 4;
  const LossTerms early = pose_losses(out, tg, f.table, cfg, 1), late = pose_losses(out, tg, f.table, cfg, 2);
  const model::TrainConfig& t = cfg.train;
  const double base = t.alpha * early.seg.item() + t.beta * early.kp.item() + t.gamma * early.geom.item();
  const double pose = early.rot.item() + t.mu * early.t.item();
  EXPECT_GT(pose, 0.0);
  EXPECT_NEAR(early.total.item(), base + t.delta_first * pose, 1e-5);
  EXPECT_NEAR(late.total.item(), base + t.delta_second * pose, 1e-5);
}

TEST(PoseLoss, NoObjectGivesZeroRotationLoss) {
  Fixture f;
  f.labels.assign(B * N, 0);
  const model::BatchTargets tg = f.targets();
  const auto out = f.outputs(tg, 0.01);
  const LossInputs in = make_loss_inputs(out, tg, f.table, {});
  EXPECT_EQ(in.R_pred.size(0), 0);
  const LossTerms terms = compute_losses(in, LossWeights{});
  EXPECT_EQ(terms.rot.item(), 0.0);
  EXPECT_TRUE(terms.first_non_finite().empty());
}

TEST(PoseLoss, MissingModelPointsNameTheClass) {
  Fixture f;
  const model::BatchTargets tg = f.targets();
  const auto out = f.outputs(tg, 0.01);
  ModelPointTable partial(P, 11);
  data::Points3 one(1, 3);
  one << 0.01, 0.02, 0.03;
  partial.add(1, one);
  partial.add(2, one);
  const std::string msg = test::error_message([&] { make_loss_inputs(out, tg, partial, {}); });
  EXPECT_NE(msg.find("class 3"), std::string::npos) << msg;
}

TEST(ModelPointTable, FixedSubsamplePerClass) {
  data::Points3 pts(50, 3);
  for (int i = 0; i < 50; ++i) pts.row(i) << i, 2 * i, 3 * i;
  ModelPointTable a(20, 3), b(20, 3), c(20, 4);
  a.add(5, pts);
  b.add(7, pts);  // another class first: class 5's draw must not depend on it
  b.add(5, pts);
  c.add(5, pts);
  EXPECT_TRUE(test::all_close(a.points(5), b.points(5), 0, 0));
  EXPECT_FALSE(test::all_close(a.points(5), c.points(5), 0, 0));
  EXPECT_FALSE(test::all_close(b.points(5), b.points(7), 0, 0));
  // Distinct model rows when M >= P.
  std::set<float> xs;
  for (float x : a.points(5).select(1, 0).to_vector<float>()) xs.insert(x);
  EXPECT_EQ(xs.size(), 20u);
  // M < P: every model point appears.
  ModelPointTable big(80, 3);
  big.add(1, pts);
  std::set<float> all;
  for (float x : big.points(1).select(1, 0).to_vector<float>()) all.insert(x);
  EXPECT_EQ(all.size(), 50u);
  EXPECT_EQ(a.classes(), (std::vector<int64_t>{5}));
  EXPECT_NE(test::error_message([&] { a.points(6); }).find("class 6"), std::string::npos);
}

}  // namespace
}  // namespace kg::train

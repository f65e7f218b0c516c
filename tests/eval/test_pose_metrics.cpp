// ADD / ADD-S / VOCap AUC / summary rows against hand-worked cases and a brute-force ADD-S.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include <Eigen/Geometry>

#include "core/check.h"
#include "eval/pose_metrics.h"
#include "eval/scoring.h"
#include "tiny_root.h"

using namespace kg::eval;
using kg::eval::test::make_pose;
using kg::eval::test::tiny_model;

namespace {
constexpr double kInf = std::numeric_limits<double>::infinity();

InstanceScore inst(int cls, double add, double adds) {
  InstanceScore s;
  s.class_id = cls;
  s.found = std::isfinite(add);
  s.add = add;
  s.adds = adds;
  return s;
}

// Brute force ADD-S: for each GT-posed point, the nearest prediction-posed point.
double adds_brute(const ModelCloud& m, const Pose& gt, const Pose& pred) {
  double sum = 0;
  for (Eigen::Index i = 0; i < m.rows(); ++i) {
    const Eigen::Vector3d q = gt.R * m.row(i).transpose() + gt.t;
    double best = kInf;
    for (Eigen::Index j = 0; j < m.rows(); ++j) {
      best = std::min(best, (q - (pred.R * m.row(j).transpose() + pred.t)).norm());
    }
    sum += best;
  }
  return sum / static_cast<double>(m.rows());
}
}  // namespace

// rec' = [0, .02, .04, .1], prec' = [0, .5, 1, 1]: AP = .02·.5 + .02·1 + .06·1 = .09 → ×10 = 90 %.
TEST(PoseAuc, AllWithinCap) { EXPECT_NEAR(pose_auc({0.04, 0.02}), 90.0, 1e-12); }

// n = 4; 0.2 and ∞ fail. rec' = [0, .01, .05, .1], prec' = [0, .25, .5, .5]:
// .01·.25 + .04·.5 + .05·.5 = .0475 → 47.5 %.
TEST(PoseAuc, SomeBeyondCap) { EXPECT_NEAR(pose_auc({0.05, 0.2, 0.01, kInf}), 47.5, 1e-12); }

TEST(PoseAuc, AllMissingOrBeyondIsZero) {
  EXPECT_EQ(pose_auc({kInf, kInf, kInf}), 0.0);
  EXPECT_EQ(pose_auc({0.15, 0.3}), 0.0);
  EXPECT_EQ(pose_auc({}), 0.0);
  EXPECT_EQ(pose_auc({std::nan("")}), 0.0);
}

// Ties: rec' = [0, .03, .03, .1], prec' = [0, .5, 1, 1]; VOCap sums only where rec changes:
// .03·.5 + .07·1 = .085 → 85 % (right-endpoint step integral, not the 70 % of the exact area).
TEST(PoseAuc, TiesSkipZeroWidthSteps) { EXPECT_NEAR(pose_auc({0.03, 0.03}), 85.0, 1e-12); }

// d == cap is kept (only d > cap becomes ∞), and its step spans [0, 0.1]: 100 %.
TEST(PoseAuc, DistanceAtCapIsKept) {
  EXPECT_NEAR(pose_auc({0.1}), 100.0, 1e-12);
  EXPECT_NEAR(pose_auc({0.0}), 100.0, 1e-12);
  EXPECT_NEAR(pose_auc({std::nextafter(0.1, 1.0)}), 0.0, 1e-12);
}

// Closed form of facts.md §4 on an irregular set: 100·10·[Σ (d_k − d_{k−1})·k/n + (0.1 − d_m)·m/n].
TEST(PoseAuc, MatchesClosedForm) {
  const std::vector<double> d = {0.003, 0.0071, 0.012, 0.012, 0.05, 0.0999, 0.1001, kInf, 0.0305};
  std::vector<double> s;
  for (double x : d)
    if (x <= 0.1) s.push_back(x);
  std::sort(s.begin(), s.end());
  const double n = static_cast<double>(d.size());
  double acc = 0, prev = 0;
  for (size_t k = 0; k < s.size(); ++k) {
    acc += (s[k] - prev) * static_cast<double>(k + 1) / n;
    prev = s[k];
  }
  acc += (0.1 - prev) * static_cast<double>(s.size()) / n;
  EXPECT_NEAR(pose_auc(d), 1000.0 * acc, 1e-10);
}

TEST(PoseAccuracy, StrictlyBelowWithMissesInDenominator) {
  EXPECT_NEAR(pose_accuracy_below({0.01, 0.02, 0.019, kInf}, 0.02), 50.0, 1e-12);
  EXPECT_EQ(pose_accuracy_below({}, 0.02), 0.0);
}

TEST(PoseAdd, IdentityIsZeroAndTranslationIsItsNorm) {
  const ModelPoints model(tiny_model(3));
  const Pose gt = make_pose(1, 2, 3, 0.7, {0.1, -0.2, 0.9});
  EXPECT_NEAR(pose_add(model, gt, gt), 0.0, 1e-15);
  EXPECT_NEAR(pose_adds(model, gt, gt), 0.0, 1e-15);
  Pose shifted = gt;
  shifted.t += Eigen::Vector3d(0.003, 0.0, 0.004);
  EXPECT_NEAR(pose_add(model, gt, shifted), 0.005, 1e-12);
  Pose broken = gt;
  broken.t.x() = std::nan("");
  EXPECT_EQ(pose_add(model, gt, broken), kMissedDistance);
  EXPECT_EQ(pose_adds(model, gt, broken), kMissedDistance);
}

// A model with 8-fold symmetry about z (rings of 8 points): rotating by 45° about z maps it onto itself.
TEST(PoseAdds, SymmetryRotationGivesZeroWhileAddDoesNot) {
  ModelCloud m(8 * 5, 3);
  for (int h = 0; h < 5; ++h)
    for (int k = 0; k < 8; ++k) {
      const double a = k * M_PI / 4;
      m.row(h * 8 + k) << 0.05 * std::cos(a), 0.05 * std::sin(a), -0.04 + 0.02 * h;
    }
  const ModelPoints model(m);
  const Pose gt = make_pose(1, -1, 2, 0.6, {0.02, 0.03, 0.8});
  Pose pred = gt;
  pred.R = gt.R * Eigen::AngleAxisd(M_PI / 4, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  EXPECT_LT(pose_adds(model, gt, pred), 1e-12);
  // Each ring point moves by the chord 2·r·sin(22.5°) ≈ 3.8 cm.
  EXPECT_NEAR(pose_add(model, gt, pred), 2 * 0.05 * std::sin(M_PI / 8), 1e-12);
}

TEST(PoseAdds, KdTreeEqualsBruteForce) {
  const ModelCloud m = tiny_model(7, 500);
  const ModelPoints model(m);
  for (int trial = 0; trial < 6; ++trial) {
    const Pose gt = make_pose(1, trial, 2, 0.3 * trial, {0.01 * trial, 0.0, 0.8});
    const Pose pred = make_pose(trial, 1, -1, 0.5 + 0.2 * trial, {0.01, 0.02 * trial, 0.85});
    EXPECT_NEAR(pose_adds(model, gt, pred), adds_brute(m, gt, pred), 1e-12) << "trial " << trial;
    EXPECT_LE(pose_adds(model, gt, pred), pose_add(model, gt, pred) + 1e-15);
  }
}

TEST(PoseModel, RejectsEmptyAndNonFinite) {
  EXPECT_THROW(ModelPoints(ModelCloud(0, 3), "x.xyz"), kg::Error);
  ModelCloud bad = tiny_model(1, 4);
  bad(2, 1) = std::nan("");
  try {
    ModelPoints p(bad, "models/foo/points.xyz");
    FAIL() << "no throw";
  } catch (const kg::Error& e) {
    EXPECT_NE(std::string(e.what()).find("models/foo/points.xyz"), std::string::npos) << e.what();
  }
}

TEST(PoseSymmetric, SetsDiffer) {
  EXPECT_TRUE(is_symmetric(13, SymmetricSet::ycb));
  EXPECT_FALSE(is_symmetric(1, SymmetricSet::ycb));
  EXPECT_TRUE(is_symmetric(1, SymmetricSet::bop));
  EXPECT_FALSE(is_symmetric(2, SymmetricSet::bop));
  EXPECT_EQ(parse_symmetric_set("bop"), SymmetricSet::bop);
  EXPECT_THROW(parse_symmetric_set("BOP19"), kg::Error);
}

// Class 1: three instances at 1 cm → AUC 93.33; class 2: one miss → 0. Mean of classes = 46.67.
// Pooled (n = 4): rec' = [0, .01, .01, .01, .1], prec' = [0, .25, .5, .75, .75] → .01·.25 + .09·.75 = .07
// → 70.
TEST(PoseSummary, PooledAndMeanOfClassesDiffer) {
  const std::vector<InstanceScore> s = {inst(1, 0.01, 0.01), inst(1, 0.01, 0.01), inst(1, 0.01, 0.01),
                                        inst(2, kInf, kInf)};
  const EvalSummary sum = summarize(s);
  ASSERT_EQ(sum.classes.size(), 2u);
  EXPECT_EQ(sum.classes[0].name, "002_master_chef_can");
  EXPECT_EQ(sum.classes[0].instances, 3);
  EXPECT_EQ(sum.classes[1].missed, 1);
  EXPECT_NEAR(sum.classes[0].metrics.adds_auc, 280.0 / 3.0, 1e-10);
  EXPECT_NEAR(sum.classes[1].metrics.adds_auc, 0.0, 1e-12);
  EXPECT_NEAR(sum.mean.adds_auc, 140.0 / 3.0, 1e-10);
  EXPECT_NEAR(sum.all.adds_auc, 70.0, 1e-10);
  EXPECT_NEAR(sum.all.adds_2cm, 75.0, 1e-12);
  EXPECT_NEAR(sum.mean.adds_2cm, 50.0, 1e-12);
  EXPECT_EQ(sum.instances, 4);
  EXPECT_EQ(sum.missed, 1);
}

// ADD(S) takes ADD-S for the chosen symmetric set only: bowl (13) is symmetric in both, master chef can (1)
// only in BOP's list.
TEST(PoseSummary, AddSymUsesTheChosenSymmetricSet) {
  const std::vector<InstanceScore> s = {inst(13, 0.5, 0.0), inst(1, 0.5, 0.0)};
  const EvalSummary ycb = summarize(s, SymmetricSet::ycb);
  const EvalSummary bop = summarize(s, SymmetricSet::bop);
  ASSERT_EQ(ycb.classes.size(), 2u);
  EXPECT_NEAR(ycb.classes[1].metrics.addsym_auc, 100.0, 1e-12);  // class 13
  EXPECT_NEAR(ycb.classes[0].metrics.addsym_auc, 0.0, 1e-12);    // class 1, ADD = 0.5 m fails
  EXPECT_NEAR(bop.classes[0].metrics.addsym_auc, 100.0, 1e-12);
  EXPECT_NEAR(ycb.all.addsym_auc, 50.0, 1e-12);
  EXPECT_NEAR(bop.all.addsym_auc, 100.0, 1e-12);
  EXPECT_NEAR(ycb.all.add_auc, 0.0, 1e-12);
}

TEST(PoseSummary, RejectsUnknownClass) {
  EXPECT_THROW(summarize({inst(22, 0.0, 0.0)}), kg::Error);
  EXPECT_THROW(summarize({inst(0, 0.0, 0.0)}), kg::Error);
}

// The diagnostics beside the metrics: a prediction 3 cm off along x and turned 10 degrees about z has t_err
// 0.03 m and r_err 10 degrees; a missed object has infinite errors and is left out of the medians, and the
// rotation median takes only the asymmetric classes.
TEST(PoseErrors, TranslationAndRotationErrorsAndTheirMedians) {
  EXPECT_NEAR(rotation_error_deg(Eigen::Matrix3d::Identity(), make_pose(1, 2, 3, M_PI / 2, {0, 0, 0}).R),
              90.0, 1e-9);
  EXPECT_NEAR(rotation_error_deg(make_pose(0, 1, 0, 0.3, {0, 0, 0}).R, make_pose(0, 1, 0, 0.3, {0, 0, 0}).R),
              0.0, 1e-6);
  EXPECT_NEAR(rotation_error_deg(Eigen::Matrix3d::Identity(), make_pose(1, 0, 0, M_PI, {0, 0, 0}).R), 180.0,
              1e-6);

  ModelSet models;
  for (int c : {1, 5, 13}) models.emplace(c, ModelPoints(tiny_model(c)));
  const Pose g1 = make_pose(0, 0, 1, 0.3, {0.05, 0.02, 0.8});
  const Pose g2 = make_pose(1, 1, 0, 1.1, {-0.1, 0.03, 0.9});
  const Pose g3 = make_pose(0, 1, 0, 0.4, {0.04, 0.01, 0.8});
  std::vector<FrameGt> gt(1);
  gt[0].frame = "0048/000001";
  gt[0].objects = {{1, g1}, {5, g2}, {13, g3}, {1, g1}};
  Pose p1 = g1;
  p1.t += Eigen::Vector3d(0.03, 0, 0);
  p1.R = g1.R * Eigen::AngleAxisd(10.0 * M_PI / 180.0, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  Pose p2 = g2;
  p2.t += Eigen::Vector3d(0, 0.01, 0);
  Pose p3 = g3;  // class 13 (symmetric): rotated 40 degrees, out of the rotation median
  p3.t += Eigen::Vector3d(0, 0, 0.05);
  p3.R = g3.R * Eigen::AngleAxisd(40.0 * M_PI / 180.0, Eigen::Vector3d::UnitX()).toRotationMatrix();
  // The second class-1 object takes the same best prediction; class 7 is absent: p1 scores both class-1 rows.
  const std::vector<std::vector<PosePrediction>> pred = {{{1, p1, 0.9}, {5, p2, 0.8}, {13, p3, 0.7}}};
  std::vector<InstanceScore> sc = score_frames(gt, pred, models);
  ASSERT_EQ(sc.size(), 4u);
  EXPECT_NEAR(sc[0].t_err, 0.03, 1e-12);
  EXPECT_NEAR(sc[0].r_err_deg, 10.0, 1e-9);
  EXPECT_NEAR(sc[1].t_err, 0.01, 1e-12);
  EXPECT_NEAR(sc[1].r_err_deg, 0.0, 1e-5);
  EXPECT_NEAR(sc[2].r_err_deg, 40.0, 1e-9);
  // Make the fourth a miss by hand (as score_frames reports one).
  sc[3] = InstanceScore{};
  sc[3].class_id = 1;
  const EvalSummary sum = summarize(sc);
  EXPECT_EQ(sum.missed, 1);
  EXPECT_EQ(sum.errors.found, 3);
  EXPECT_NEAR(sum.errors.median_t_cm, 3.0, 1e-9);           // {1, 3, 5} cm
  EXPECT_NEAR(sum.errors.p90_t_cm, 3.0 + 0.8 * 2.0, 1e-9);  // linear between order statistics
  EXPECT_EQ(sum.errors.asymmetric_found, 2);
  EXPECT_NEAR(sum.errors.median_r_deg, 5.0, 1e-5);  // {0, 10}
  EXPECT_TRUE(std::isnan(summarize({inst(1, kInf, kInf)}).errors.median_t_cm));
}

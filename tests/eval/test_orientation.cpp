// Orientation diagnostics on hand-made rotations: yaw about the true z axis and its circular spread, the
// rotation error modulo the bare shape's symmetry, and the keypoint-offset accumulation.
#include <gtest/gtest.h>

#include <cmath>
#include <complex>

#include <Eigen/Geometry>

#include "core/check.h"
#include "core/tensor.h"
#include "eval/model_predict.h"
#include "eval/orientation.h"
#include "eval/pose_metrics.h"
#include "eval/scoring.h"
#include "eval/shape_symmetry.h"
#include "test_util.h"
#include "tiny_root.h"

using namespace kg::eval;
using Eigen::Matrix3d;
using Eigen::Vector3d;
using kg::eval::test::turn;

namespace {

// A table seen by a tilted camera: object z along the table normal, then the object's yaw about it.
Matrix3d on_table(double yaw_deg) { return turn(110, {1, 0.2, 0}) * turn(yaw_deg, Vector3d::UnitZ()); }

// The circular standard deviation written out independently, with complex numbers.
double reference_circular_std_deg(const std::vector<double>& deg) {
  std::complex<double> sum = 0;
  for (double d : deg) sum += std::polar(1.0, d * M_PI / 180.0);
  return std::sqrt(-2.0 * std::log(std::abs(sum) / static_cast<double>(deg.size()))) * 180.0 / M_PI;
}

// score_frames on one frame per truth, every prediction `pred(i)`, then summarize.
template <class Pred>
EvalSummary score_class(int cls, const std::vector<double>& yaws, Pred pred) {
  ModelSet models;
  models.emplace(cls, ModelPoints(test::tiny_model(cls)));
  std::vector<FrameGt> gt;
  std::vector<std::vector<PosePrediction>> preds;
  for (size_t i = 0; i < yaws.size(); ++i) {
    Pose g;
    g.R = on_table(yaws[i]);
    g.t = {0.05, 0.0, 0.8};
    gt.push_back({"0048/00000" + std::to_string(i), {{cls, g}}});
    Pose p = g;
    p.R = pred(i, g.R);
    preds.push_back({{cls, p, 1.0}});
  }
  return evaluate_frames(gt, preds, models);
}

}  // namespace

TEST(OrientationYaw, MeasuresTheTurnAboutTheTrueZAxis) {
  const YawPair a = yaw_about_true_z(on_table(10), on_table(10));
  EXPECT_NEAR(a.truth, a.pred, 1e-9);
  // Yaws of objects on one table differ by their turn about the normal, and a prediction tilted about its own
  // x axis keeps its yaw.
  const YawPair b = yaw_about_true_z(on_table(10), on_table(55) * turn(30, Vector3d::UnitX()));
  EXPECT_NEAR(angle_distance_deg(b.pred, a.truth), 45.0, 1e-9);
  EXPECT_NEAR(b.truth, a.truth, 1e-9);
  // A predicted x axis along the true z axis has no yaw.
  EXPECT_TRUE(std::isnan(yaw_about_true_z(on_table(0), on_table(0) * turn(-90, Vector3d::UnitY())).pred));
  // The true z axis along the camera x axis: the reference falls back to the camera y axis, still defined.
  const Matrix3d z_along_camera_x = turn(90, Vector3d::UnitY());
  const YawPair c = yaw_about_true_z(z_along_camera_x, z_along_camera_x * turn(20, Vector3d::UnitZ()));
  EXPECT_NEAR(angle_distance_deg(c.pred, c.truth), 20.0, 1e-9);
}

TEST(OrientationYaw, AngleDistanceAndCircularStd) {
  EXPECT_NEAR(angle_distance_deg(350, 10), 20.0, 1e-12);
  EXPECT_NEAR(angle_distance_deg(-170, 170), 20.0, 1e-12);
  EXPECT_NEAR(angle_distance_deg(0, 180), 180.0, 1e-12);
  EXPECT_EQ(circular_std_deg({12, 12, 12}), 0.0);
  EXPECT_TRUE(std::isnan(circular_std_deg({12})));
  // Wrap-around: 350 and 10 spread as little as -10 and 10.
  EXPECT_NEAR(circular_std_deg({350, 10}), circular_std_deg({-10, 10}), 1e-9);
  EXPECT_NEAR(circular_std_deg({-40, 0, 30, 75}), reference_circular_std_deg({-40, 0, 30, 75}), 1e-9);
  EXPECT_NEAR(circular_std_deg({0, 180}), std::sqrt(-2.0 * std::log(1e-12)) * 180.0 / M_PI, 1e-6);  // the cap
}

// The failure the diagnostic is for: one rotation for every instance of a class.
TEST(OrientationStats, ConstantPredictionHasNoYawSpread) {
  const std::vector<double> yaws = {-50, -10, 20, 75, 140};
  const Matrix3d constant = on_table(30);
  const EvalSummary s = score_class(15, yaws, [&](size_t, const Matrix3d&) { return constant; });
  ASSERT_EQ(s.classes.size(), 1u);
  const OrientationStats& o = s.classes[0].orientation;
  EXPECT_EQ(o.yaw_found, 5);
  EXPECT_NEAR(o.pred_yaw_spread_deg, 0.0, 1e-5);
  EXPECT_NEAR(o.true_yaw_spread_deg, reference_circular_std_deg(yaws), 1e-6);
  // |30 − yaw|: {80, 40, 10, 45, 110} -> median 45.
  EXPECT_NEAR(o.median_yaw_err_deg, 45.0, 1e-6);
  // The drill (15) has no shape symmetry: the modulo error is the full error.
  EXPECT_NEAR(o.median_r_shape_deg, o.median_r_full_deg, 1e-9);
  // ALL: the drill's shape fixes its yaw, so it is the one class of the means.
  EXPECT_EQ(s.orientation.yaw_classes, 1);
  EXPECT_NEAR(s.orientation.pred_yaw_spread_deg, o.pred_yaw_spread_deg, 1e-12);
  EXPECT_NEAR(s.orientation.true_yaw_spread_deg, o.true_yaw_spread_deg, 1e-12);

  // A correct model: the predicted spread is the true one, no yaw error.
  const EvalSummary right = score_class(15, yaws, [](size_t, const Matrix3d& R) { return R; });
  EXPECT_NEAR(right.classes[0].orientation.pred_yaw_spread_deg,
              right.classes[0].orientation.true_yaw_spread_deg, 1e-6);
  EXPECT_NEAR(right.classes[0].orientation.median_yaw_err_deg, 0.0, 1e-6);
}

TEST(OrientationStats, CansDoNotCountInTheMeanSpreads) {
  const EvalSummary s = score_class(1, {0, 90, 200}, [](size_t, const Matrix3d&) { return on_table(0); });
  EXPECT_TRUE(std::isfinite(s.classes[0].orientation.pred_yaw_spread_deg));  // per class it is still shown
  EXPECT_EQ(s.orientation.yaw_classes, 0);
  EXPECT_TRUE(std::isnan(s.orientation.pred_yaw_spread_deg));
  EXPECT_TRUE(std::isnan(s.orientation.median_yaw_err_deg));
  // Turned about the can's axis: 0 modulo the shape, whatever the full error.
  EXPECT_NEAR(s.orientation.median_r_shape_deg, 0.0, 1e-6);
  EXPECT_NEAR(s.orientation.median_r_full_deg, 90.0, 1e-6);
}

TEST(ShapeSymmetry, BoxTurnedHalfAboutASymmetryAxisIsRightModuloItsShape) {
  const Matrix3d R = turn(37, {0.3, -1, 0.5});
  for (int cls : {2, 3, 7, 8, 9}) {
    for (int axis = 0; axis < 3; ++axis) {
      const Matrix3d pred = R * turn(180, Vector3d::Unit(axis));
      EXPECT_NEAR(rotation_error_deg(R, pred), 180.0, 1e-6) << cls;
      EXPECT_NEAR(rotation_error_modulo_shape_deg(cls, R, pred), 0.0, 1e-5) << cls;
    }
    // Not a symmetry of a box with three different sides: a quarter turn.
    EXPECT_NEAR(rotation_error_modulo_shape_deg(cls, R, R * turn(90, Vector3d::UnitZ())), 90.0, 1e-6) << cls;
  }
  // The elliptic bottles: only the half turn about their axis.
  for (int cls : {5, 12}) {
    EXPECT_NEAR(rotation_error_modulo_shape_deg(cls, R, R * turn(180, Vector3d::UnitZ())), 0.0, 1e-5) << cls;
    EXPECT_NEAR(rotation_error_modulo_shape_deg(cls, R, R * turn(180, Vector3d::UnitX())), 180.0, 1e-6)
        << cls;
  }
  // The square prisms: a quarter turn about the square's axis.
  EXPECT_NEAR(rotation_error_modulo_shape_deg(16, R, R * turn(90, Vector3d::UnitZ())), 0.0, 1e-5);
  EXPECT_NEAR(rotation_error_modulo_shape_deg(21, R, R * turn(90, Vector3d::UnitY())), 0.0, 1e-5);
  EXPECT_NEAR(rotation_error_modulo_shape_deg(21, R, R * turn(180, Vector3d(1, 0, 1))), 0.0, 1e-5);
  EXPECT_GT(rotation_error_modulo_shape_deg(21, R, R * turn(90, Vector3d::UnitZ())), 60.0);
  EXPECT_NEAR(rotation_error_modulo_shape_deg(19, R, R * turn(180, Vector3d::UnitX())), 0.0, 1e-5);
}

TEST(ShapeSymmetry, SolidOfRevolutionCountsOnlyTheAxisAngle) {
  const Matrix3d R = turn(-64, {1, 2, 0.5});
  for (int cls : {1, 4, 6, 13}) {
    EXPECT_NEAR(rotation_error_modulo_shape_deg(cls, R, R * turn(73, Vector3d::UnitZ())), 0.0, 1e-5) << cls;
    // The axis tilted by 30 degrees, and then any turn about it: 30.
    const Matrix3d tilted = R * turn(30, Vector3d::UnitX()) * turn(120, Vector3d::UnitZ());
    EXPECT_NEAR(rotation_error_modulo_shape_deg(cls, R, tilted), 30.0, 1e-6) << cls;
  }
  // The marker's axis is x.
  EXPECT_NEAR(rotation_error_modulo_shape_deg(18, R, R * turn(140, Vector3d::UnitX())), 0.0, 1e-5);
  EXPECT_NEAR(rotation_error_modulo_shape_deg(18, R, R * turn(140, Vector3d::UnitZ())), 140.0, 1e-6);
}

TEST(ShapeSymmetry, TableCoversEveryClassWithRotations) {
  for (int cls = 1; cls <= 21; ++cls) {
    const ShapeSymmetry& s = shape_symmetry(cls);
    EXPECT_FALSE(s.description.empty()) << cls;
    for (const Matrix3d& S : s.turns) {
      EXPECT_LT((S.transpose() * S - Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-12) << cls;
      EXPECT_NEAR(S.determinant(), 1.0, 1e-12) << cls;
      if (s.axis) {
        EXPECT_NEAR(std::abs((S * *s.axis).dot(*s.axis)), 1.0, 1e-12) << cls;
      }
    }
    // No symmetry: the modulo error is the full error.
    if (!s.axis && s.turns.empty()) {
      const Matrix3d a = turn(20, {1, 1, 0}), b = turn(100, {0, 1, 3});
      EXPECT_NEAR(rotation_error_modulo_shape_deg(cls, a, b), rotation_error_deg(a, b), 1e-9) << cls;
    }
    EXPECT_EQ(shape_fixes_yaw(cls), cls != 1 && cls != 4 && cls != 6 && cls != 13) << cls;
  }
  EXPECT_EQ(shape_symmetry(16).turns.size(), 7u);
  EXPECT_NE(kg::test::error_message([] { shape_symmetry(22); }).find("22"), std::string::npos);
}

TEST(KeypointOffsets, MeanErrorPerKeypointOverTheClassPoints) {
  // B = 1, K = 2, N = 3: point 0 is background; points 1, 2 are class 5. Errors (m): keypoint 0 {0.03, 0.01}
  // (3-4-0 style: 0.03 along x, 0.01 along z), keypoint 1 {0.05 (3-4-5), 0}.
  const kg::Tensor truth = kg::from_vector(std::vector<float>(18, 0.1f), {1, 2, 3, 3});
  std::vector<float> p(18, 0.1f);
  p[0] = 5.0f;  // background: ignored
  p[1 * 3 + 0] += 0.03f;
  p[2 * 3 + 2] += 0.01f;
  p[(3 + 1) * 3 + 0] += 0.03f;
  p[(3 + 1) * 3 + 1] += 0.04f;
  const kg::Tensor pred = kg::from_vector(p, {1, 2, 3, 3});
  const kg::Tensor labels = kg::from_vector(std::vector<int64_t>{0, 5, 5}, {1, 3});
  std::map<int, KeypointOffsetStats> acc;
  accumulate_keypoint_offsets(pred, truth, labels, acc);
  accumulate_keypoint_offsets(pred, truth, labels, acc);  // a second batch adds up
  ASSERT_EQ(acc.size(), 1u);
  const KeypointOffsetStats& k = acc.at(5);
  EXPECT_EQ(k.points, 4);
  ASSERT_EQ(k.mean_cm().size(), 2u);
  EXPECT_NEAR(k.mean_cm()[0], 2.0, 1e-5);  // (3 + 1) / 2 cm
  EXPECT_NEAR(k.mean_cm()[1], 2.5, 1e-5);  // (5 + 0) / 2 cm
  EXPECT_NEAR(k.mean_over_keypoints_cm(), 2.25, 1e-5);

  EvalSummary s = summarize({});
  add_keypoint_offsets(s, acc);
  EXPECT_EQ(s.kp_offsets.points, 4);
  EXPECT_NEAR(s.kp_offsets.mean_over_keypoints_cm(), 2.25, 1e-5);
  const kg::Tensor short_labels = kg::from_vector(std::vector<int64_t>{0, 5}, {1, 2});
  const std::string msg =
      kg::test::error_message([&] { accumulate_keypoint_offsets(pred, truth, short_labels, acc); });
  EXPECT_NE(msg.find("accumulate_keypoint_offsets"), std::string::npos) << msg;
}

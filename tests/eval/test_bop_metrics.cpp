// BOP's pose errors on hand-computed cases: a pose off by a symmetry scores as exact, a translation of known
// size gives known MSSD / MSPD, VSD on small depth images with known visible surfaces, the symmetry
// discretisation and the average recall.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "core/check.h"
#include "eval/bop_metrics.h"
#include "test_util.h"
#include "tiny_root.h"

using namespace kg::eval;
using kg::eval::test::turn;

namespace {

// An asymmetric-looking set of points with a 180 deg symmetry about z: (x, y, z) and (-x, -y, z) both
// present.
ModelCloud symmetric_about_z() {
  ModelCloud m(6, 3);
  m << 0.05, 0.01, 0.02, -0.05, -0.01, 0.02, 0.02, -0.03, -0.01, -0.02, 0.03, -0.01, 0.0, 0.04, 0.03, 0.0,
      -0.04, 0.03;
  return m;
}

Eigen::Matrix3d camera() {
  Eigen::Matrix3d K;
  K << 500, 0, 320, 0, 500, 240, 0, 0, 1;
  return K;
}

Pose at(double x, double y, double z, const Eigen::Matrix3d& R = Eigen::Matrix3d::Identity()) {
  Pose p;
  p.R = R;
  p.t = Eigen::Vector3d(x, y, z);
  return p;
}

}  // namespace

TEST(BopMetrics, SymmetryTransformationsAsBopToolkit) {
  EXPECT_EQ(symmetry_transformations({}, {}).size(), 1u);  // the identity
  Eigen::Matrix4d flip = Eigen::Matrix4d::Identity();
  flip.topLeftCorner<3, 3>() = turn(180, Eigen::Vector3d::UnitZ());
  EXPECT_EQ(symmetry_transformations({flip}, {}).size(), 2u);
  ContinuousSymmetry c;
  c.axis = Eigen::Vector3d(0, 0, 2);
  c.offset = Eigen::Vector3d(0.01, 0.02, 0.0);
  const auto cont = symmetry_transformations({}, {c}, 0.01);
  EXPECT_EQ(cont.size(), 315u);  // ceil(pi / 0.01)
  EXPECT_EQ(symmetry_transformations({flip}, {c}, 0.01).size(), 630u);
  for (const SymmetryTransform& s : cont) {
    EXPECT_NEAR((s.R.transpose() * s.R - Eigen::Matrix3d::Identity()).norm(), 0, 1e-12);
    EXPECT_NEAR((s.R * c.offset + s.t - c.offset).norm(), 0, 1e-12) << "the axis through the offset is fixed";
  }
  EXPECT_NEAR(Eigen::AngleAxisd(cont[1].R).angle(), 2 * M_PI / 315, 1e-12);
  ContinuousSymmetry zero;
  zero.axis = Eigen::Vector3d::Zero();
  EXPECT_THROW(symmetry_transformations({}, {zero}), kg::Error);
  EXPECT_THROW(symmetry_transformations({}, {}, 0.0), kg::Error);
}

TEST(BopMetrics, MssdAndMspdOfASymmetryAndOfAKnownTranslation) {
  const ModelCloud m = symmetric_about_z();
  Eigen::Matrix4d flip = Eigen::Matrix4d::Identity();
  flip.topLeftCorner<3, 3>() = turn(180, Eigen::Vector3d::UnitZ());
  const auto syms = symmetry_transformations({flip}, {});
  const auto none = symmetry_transformations({}, {});
  const Pose gt = at(0.02, -0.01, 0.7, turn(40, {1, 2, 0}));
  Pose est = gt;
  est.R = gt.R * turn(180, Eigen::Vector3d::UnitZ());  // off by the symmetry
  EXPECT_NEAR(mssd(m, est, gt, syms), 0.0, 1e-12);
  EXPECT_NEAR(mspd(m, est, gt, camera(), syms), 0.0, 1e-9);
  EXPECT_GT(mssd(m, est, gt, none), 0.05) << "without the symmetry the same pose is far off";
  // 1 cm along the camera's x: every point moves by exactly 1 cm; a model in its z = 0.02 plane at depth
  // 0.7 + 0.02 moves by fx * 0.01 / 0.72 pixels everywhere.
  ModelCloud plane(4, 3);
  plane << 0.03, 0.0, 0.02, -0.03, 0.01, 0.02, 0.0, 0.04, 0.02, 0.01, -0.02, 0.02;
  const Pose g = at(0.0, 0.0, 0.7);
  const Pose e = at(0.01, 0.0, 0.7);
  EXPECT_NEAR(mssd(plane, e, g, none), 0.01, 1e-12);
  EXPECT_NEAR(mspd(plane, e, g, camera(), none), 500 * 0.01 / 0.72, 1e-9);
  EXPECT_THROW(mssd(ModelCloud(0, 3), e, g, none), kg::Error);
  EXPECT_THROW(mssd(plane, e, g, {}), kg::Error);
}

TEST(BopMetrics, DistanceImage) {
  cv::Mat d(480, 640, CV_32F, cv::Scalar(0));
  d.at<float>(240, 320) = 1.0f;        // at the principal point: distance = depth
  d.at<float>(240, 820 - 320) = 2.0f;  // u = 500: x = (500 - 320) / 500 * 2 = 0.72
  const cv::Mat dist = depth_to_distance(d, camera());
  EXPECT_DOUBLE_EQ(dist.at<double>(240, 320), 1.0);
  EXPECT_NEAR(dist.at<double>(240, 500), std::sqrt(0.72 * 0.72 + 4.0), 1e-6);
  EXPECT_EQ(dist.at<double>(0, 0), 0.0);
  EXPECT_THROW(depth_to_distance(cv::Mat(2, 2, CV_16UC1), camera()), kg::Error);
}

TEST(BopMetrics, VsdOfKnownVisibleSurfaces) {
  // 20 x 20 images at the principal point, a flat object at 1 m; the scene behind it at 2 m.
  Eigen::Matrix3d K;
  K << 500, 0, 10, 0, 500, 10, 0, 0, 1;
  const std::vector<double> taus = bop19_fraction_thresholds();
  cv::Mat gt(20, 20, CV_64F, cv::Scalar(0)), test(20, 20, CV_64F, cv::Scalar(2.0));
  gt(cv::Rect(0, 0, 10, 10)).setTo(1.0);
  gt(cv::Rect(0, 0, 10, 10)).copyTo(test(cv::Rect(0, 0, 10, 10)));
  // The estimate equal to the truth: no error at any tau.
  for (double e : vsd(test, gt, gt, K, 0.015, taus, 0.1)) EXPECT_NEAR(e, 0.0, 1e-12);
  // Shifted by half its width: both masks 100 pixels (the estimate's right half lies in front of the 2 m
  // scene), 50 in common with equal distances: error (0 + 100) / 150 at every tau.
  cv::Mat shifted(20, 20, CV_64F, cv::Scalar(0));
  shifted(cv::Rect(5, 0, 10, 10)).setTo(1.0);
  for (double e : vsd(test, shifted, gt, K, 0.015, taus, 0.1)) EXPECT_NEAR(e, 100.0 / 150.0, 1e-12);
  // 1 cm farther on the same pixels (within delta: still visible): the distance differences are 1.0-1.0001
  // cm, 0.10 of the 10 cm diameter: a cost at taus 0.05 and 0.10, none from 0.15 on.
  cv::Mat farther = gt * 1.01;
  const std::vector<double> ef = vsd(test, farther, gt, K, 0.015, taus, 0.1);
  EXPECT_NEAR(ef[0], 1.0, 1e-12);
  EXPECT_NEAR(ef[1], 1.0, 1e-12);
  for (size_t k = 2; k < ef.size(); ++k) EXPECT_NEAR(ef[k], 0.0, 1e-12) << "tau " << taus[k];
  // Behind the measured surface by more than delta (occluded) and not where the truth is: invisible.
  cv::Mat behind(20, 20, CV_64F, cv::Scalar(0));
  behind(cv::Rect(10, 10, 5, 5)).setTo(2.5);
  for (double e : vsd(test, behind, gt, K, 0.015, taus, 0.1))
    EXPECT_NEAR(e, 1.0, 1e-12) << "only the truth's";
  // Nothing visible at all scores 1.
  const cv::Mat none(20, 20, CV_64F, cv::Scalar(0));
  for (double e : vsd(test, none, none, K, 0.015, taus, 0.1)) EXPECT_EQ(e, 1.0);
  EXPECT_THROW(vsd(test, gt(cv::Rect(0, 0, 5, 5)), gt, K, 0.015, taus, 0.1), kg::Error);
}

TEST(BopMetrics, AverageRecall) {
  const double inf = std::numeric_limits<double>::infinity();
  EXPECT_DOUBLE_EQ(average_recall({0.01, 0.2, inf}, {0.05, 0.3}), (1.0 / 3 + 2.0 / 3) / 2);
  EXPECT_DOUBLE_EQ(average_recall({0.05}, {0.05}), 0.0) << "correct means strictly below the threshold";
  EXPECT_DOUBLE_EQ(average_recall({}, {0.05}), 0.0);
  EXPECT_DOUBLE_EQ(average_recall_vsd({{0.01, 0.4}, {inf, inf}}, {0.05, 0.5}),
                   ((0.5 + 0.5) / 2 + (0 + 0.5) / 2) / 2);
  EXPECT_THROW(average_recall_vsd({{0.1}, {0.1, 0.2}}, {0.3}), kg::Error);
  EXPECT_EQ(bop19_fraction_thresholds().size(), 10u);
  EXPECT_DOUBLE_EQ(bop19_fraction_thresholds().back(), 0.5);
  EXPECT_DOUBLE_EQ(bop19_mspd_thresholds_px().front(), 5.0);
}

// Back-projection against hand-computed points, pixel sampling, IP-Basic hole filling and normals.
#include <cmath>
#include <limits>
#include <map>
#include <set>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "core/check.h"
#include "data/depth_fill.h"
#include "data/normals.h"
#include "data/pointcloud.h"

namespace kg::data {
namespace {

Eigen::Matrix3d test_K() {
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  K(0, 0) = 500, K(1, 1) = 400, K(0, 2) = 3.5, K(1, 2) = 2.0;
  return K;
}

TEST(Pointcloud, BackprojectionMatchesHandComputedPoints) {
  cv::Mat raw(4, 6, CV_16UC1, cv::Scalar(0));
  raw.at<uint16_t>(0, 0) = 10000;  // 1 m at u=0, v=0
  raw.at<uint16_t>(3, 5) = 7500;   // 0.75 m at u=5, v=3
  const cv::Mat d = depth_to_metres(raw, 10000.0);
  const cv::Mat xyz = backproject(d, test_K());
  // x = (u - cx) z / fx, y = (v - cy) z / fy: (0-3.5)/500 = -0.007, (0-2)/400 = -0.005.
  const cv::Vec3f a = xyz.at<cv::Vec3f>(0, 0);
  EXPECT_FLOAT_EQ(a[0], -0.007f);
  EXPECT_FLOAT_EQ(a[1], -0.005f);
  EXPECT_FLOAT_EQ(a[2], 1.0f);
  // (5-3.5)·0.75/500 = 0.00225, (3-2)·0.75/400 = 0.001875.
  const cv::Vec3f b = xyz.at<cv::Vec3f>(3, 5);
  EXPECT_FLOAT_EQ(b[0], 0.00225f);
  EXPECT_FLOAT_EQ(b[1], 0.001875f);
  EXPECT_FLOAT_EQ(b[2], 0.75f);
  EXPECT_EQ(xyz.at<cv::Vec3f>(1, 1), cv::Vec3f(0, 0, 0));  // missing depth stays at the origin
  // factor_depth from the meta, not a hard-coded 10000.
  EXPECT_FLOAT_EQ(depth_to_metres(raw, 1000.0).at<float>(0, 0), 10.0f);
}

TEST(Pointcloud, MedianValidDepthAndTheDepthScaleHint) {
  cv::Mat d(3, 4, CV_32FC1, cv::Scalar(0));
  EXPECT_TRUE(std::isnan(median_valid_depth(d)));  // no valid pixel
  d.at<float>(0, 0) = 0.9f, d.at<float>(1, 2) = 0.5f, d.at<float>(2, 3) = 2.0f;
  EXPECT_FLOAT_EQ(median_valid_depth(d), 0.9f);  // zeros are not depths
  d.at<float>(2, 0) = 1.5f;
  EXPECT_FLOAT_EQ(median_valid_depth(d), 1.5f);  // the upper median of an even count
  EXPECT_EQ(depth_scale_warning(1.2, 10000), "");
  EXPECT_EQ(depth_scale_warning(kPlausibleDepthMin, 10000), "");
  EXPECT_EQ(depth_scale_warning(kPlausibleDepthMax, 10000), "");
  EXPECT_EQ(depth_scale_warning(std::numeric_limits<double>::quiet_NaN(), 10000), "");
  for (double m : {0.12, 12.9}) EXPECT_NE(depth_scale_warning(m, 0).find("1000"), std::string::npos) << m;
  EXPECT_NE(depth_scale_warning(12.9, 1000).find("at a depth scale of 1000"), std::string::npos);
}

TEST(Pointcloud, SamplingWrapsAroundWhenFewValidPixels) {
  cv::Mat d(4, 5, CV_32FC1, cv::Scalar(0));
  d.at<float>(0, 1) = 1, d.at<float>(2, 3) = 1, d.at<float>(3, 4) = 1;
  Generator g(7);
  const auto c = sample_pixels(d, 10, g);
  ASSERT_EQ(c.size(), 10u);
  std::map<int64_t, int> count;
  for (auto i : c) ++count[i];
  // numpy 'wrap' padding of [1, 13, 19] to 10: 1,13,19,1,13,19,1,13,19,1 (then shuffled).
  EXPECT_EQ(count[1], 4);
  EXPECT_EQ(count[13], 3);
  EXPECT_EQ(count[19], 3);
}

TEST(Pointcloud, SamplingTakesDistinctValidPixelsWhenEnough) {
  cv::Mat d(20, 30, CV_32FC1, cv::Scalar(1));
  d(cv::Rect(0, 0, 10, 20)).setTo(0);
  Generator g(3);
  const auto c = sample_pixels(d, 100, g);
  std::set<int64_t> s(c.begin(), c.end());
  EXPECT_EQ(s.size(), 100u);
  for (auto i : c) EXPECT_GE(i % 30, 10);
  Generator g2(3);
  EXPECT_EQ(sample_pixels(d, 100, g2), c);  // seeded
  const std::string msg = [&] {
    try {
      Generator g3(1);
      sample_pixels(cv::Mat(3, 3, CV_32FC1, cv::Scalar(0)), 5, g3);
    } catch (const kg::Error& e) {
      return std::string(e.what());
    }
    return std::string();
  }();
  EXPECT_NE(msg.find("no valid pixel"), std::string::npos) << msg;
}

TEST(DepthFill, FillsHolesInAPlaneAndKeepsValidDepth) {
  cv::Mat d(48, 64, CV_32FC1, cv::Scalar(0.8f));
  d(cv::Rect(20, 10, 3, 3)).setTo(0);   // small hole
  d(cv::Rect(40, 30, 12, 8)).setTo(0);  // larger hole
  const cv::Mat f = fill_depth_multiscale(d);
  EXPECT_NEAR(f.at<float>(11, 21), 0.8f, 1e-5);
  EXPECT_NEAR(f.at<float>(34, 46), 0.8f, 1e-5);
  double mn, mx;
  cv::minMaxLoc(f, &mn, &mx);
  EXPECT_NEAR(mn, 0.8, 1e-5);
  EXPECT_NEAR(mx, 0.8, 1e-5);
}

TEST(DepthFill, TopRowsAboveFirstValidPixelStayEmpty) {
  cv::Mat d(40, 40, CV_32FC1, cv::Scalar(0));
  d(cv::Rect(0, 20, 40, 20)).setTo(1.5f);
  const cv::Mat f = fill_depth_multiscale(d);
  EXPECT_EQ(f.at<float>(5, 20), 0.0f);
  EXPECT_NEAR(f.at<float>(30, 20), 1.5f, 1e-5);
  DepthFillOptions ex;
  ex.extrapolate = true;
  EXPECT_NEAR(fill_depth_multiscale(d, ex).at<float>(5, 20), 1.5f, 1e-4);
}

TEST(Normals, FrontoParallelAndTiltedPlanes) {
  const double fx = 300, fy = 300, cx = 32, cy = 24;
  cv::Mat flat(48, 64, CV_32FC1, cv::Scalar(1.0f));
  cv::Mat n = compute_normals(flat, fx, fy, cx, cy);
  cv::Vec3f c = n.at<cv::Vec3f>(24, 32);
  EXPECT_NEAR(c[2], -1.0f, 1e-5);                        // faces the camera
  EXPECT_EQ(n.at<cv::Vec3f>(2, 2), cv::Vec3f(0, 0, 0));  // border of `ring` pixels
  // Plane z = 1 + 0.5·x (x in metres): normal ∝ (0.5, 0, -1). Depth per pixel: z = 1 / (1 - 0.5 (u-cx)/fx).
  cv::Mat tilt(48, 64, CV_32FC1);
  for (int v = 0; v < 48; ++v)
    for (int u = 0; u < 64; ++u) tilt.at<float>(v, u) = static_cast<float>(1.0 / (1.0 - 0.5 * (u - cx) / fx));
  n = compute_normals(tilt, fx, fy, cx, cy, {5, 2.0, 0.05, false, false});
  const Eigen::Vector3d expect = Eigen::Vector3d(0.5, 0, -1).normalized();
  for (int u : {10, 32, 50}) {
    c = n.at<cv::Vec3f>(20, u);
    EXPECT_NEAR(c[0], expect.x(), 2e-3) << u;
    EXPECT_NEAR(c[1], expect.y(), 2e-3) << u;
    EXPECT_NEAR(c[2], expect.z(), 2e-3) << u;
  }
  // Too deep -> zero normal.
  cv::Mat deep(48, 64, CV_32FC1, cv::Scalar(2.5f));
  EXPECT_EQ(compute_normals(deep, fx, fy, cx, cy).at<cv::Vec3f>(24, 32), cv::Vec3f(0, 0, 0));
}

TEST(Pointcloud, PyramidTakesTopLeftOfEachBlock) {
  cv::Mat xyz(8, 8, CV_32FC3);
  for (int v = 0; v < 8; ++v)
    for (int u = 0; u < 8; ++u) xyz.at<cv::Vec3f>(v, u) = cv::Vec3f(float(u), float(v), 1);
  const auto p = xyz_pyramid_level(xyz, 4);
  ASSERT_EQ(p.size(), 4u * 3);
  EXPECT_EQ(p[3], 4.0f);  // (i=0, j=1) -> pixel (0, 4)
  EXPECT_EQ(p[7], 4.0f);  // (i=1, j=0) -> pixel (4, 0): y
}

}  // namespace
}  // namespace kg::data

// Readable overlays: the upscale factor and the intrinsics that go with it, the 3D box, axes and name of a
// pose on an upscaled panel, prediction beside ground truth, and the contact sheet's grid.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>

#include <opencv2/core.hpp>

#include "eval/overlay.h"
#include "test_util.h"
#include "tiny_root.h"

using namespace kg::eval;

namespace {

// Pixels of `img` within `tol` of colour c in every channel.
int near_colour(const cv::Mat& img, std::array<unsigned char, 3> c, int tol = 40) {
  int n = 0;
  for (int v = 0; v < img.rows; ++v)
    for (int u = 0; u < img.cols; ++u) {
      const cv::Vec3b p = img.at<cv::Vec3b>(v, u);
      if (std::abs(p[0] - c[0]) < tol && std::abs(p[1] - c[1]) < tol && std::abs(p[2] - c[2]) < tol) ++n;
    }
  return n;
}

ModelSet cube_model(int cls) {
  ModelCloud m(8, 3);
  for (int k = 0; k < 8; ++k)
    m.row(k) << ((k & 1) ? 0.03 : -0.03), ((k & 2) ? 0.03 : -0.03), ((k & 4) ? 0.03 : -0.03);
  ModelSet s;
  s.emplace(cls, ModelPoints(m));
  return s;
}

Eigen::Matrix3d quarter_k() {
  Eigen::Matrix3d K;
  K << 266.7, 0, 78, 0, 266.9, 60, 0, 0, 1;
  return K;
}

}  // namespace

TEST(Overlay, UpscaleFactorAndItsIntrinsics) {
  EXPECT_EQ(upscale_factor(160, 640), 4);
  EXPECT_EQ(upscale_factor(640, 640), 1);
  EXPECT_EQ(upscale_factor(700, 640), 1);
  EXPECT_EQ(upscale_factor(100, 640), 7);
  const Eigen::Matrix3d K = quarter_k(), K4 = scale_intrinsics(K, 4);
  const Eigen::Vector3d x(0.05, -0.02, 0.9);
  const Eigen::Vector3d a = K * x, b = K4 * x;
  // cv::resize's pixel centres: u' + 0.5 = 4 (u + 0.5).
  EXPECT_NEAR(b.x() / b.z(), 4 * (a.x() / a.z() + 0.5) - 0.5, 1e-9);
  EXPECT_NEAR(b.y() / b.z(), 4 * (a.y() / a.z() + 0.5) - 0.5, 1e-9);
  EXPECT_EQ(scale_intrinsics(K, 1), K);
}

TEST(Overlay, PanelIsUpscaledAndShowsTheBoxInTheClassColour) {
  const cv::Mat rgb(120, 160, CV_8UC3, cv::Scalar(0, 0, 0));
  const ModelSet models = cube_model(4);
  PosePrediction p;
  p.class_id = 4;
  p.pose.R = kg::eval::test::turn(30, {1, 1, 0});
  p.pose.t = Eigen::Vector3d(0.0, 0.0, 0.8);
  p.score = 0.87;
  const cv::Mat panel = draw_pose_panel(rgb, quarter_k(), {p}, models, "prediction");
  EXPECT_EQ(panel.cols, 640);
  EXPECT_EQ(panel.rows, 480 + 24);  // the title bar
  const int box = near_colour(panel, class_colour(4));
  EXPECT_GT(box, 500) << "twelve 2-pixel edges of a ~100-pixel box";
  // Behind the camera: nothing drawn on the image part.
  PosePrediction behind = p;
  behind.pose.t.z() = -0.8;
  const cv::Mat empty = draw_pose_panel(rgb, quarter_k(), {behind}, models, "");
  EXPECT_EQ(empty.rows, 480);
  EXPECT_EQ(cv::countNonZero(empty.reshape(1)), 0);
  // A class without model points is skipped, not an error.
  PosePrediction other = p;
  other.class_id = 9;
  EXPECT_EQ(cv::countNonZero(draw_pose_panel(rgb, quarter_k(), {other}, models, "").reshape(1)), 0);
  EXPECT_THROW(draw_pose_panel(cv::Mat(10, 10, CV_8UC1), quarter_k(), {}, models, ""), kg::Error);
}

TEST(Overlay, PredictionBesideTruthAndTheContactSheet) {
  const cv::Mat rgb(120, 160, CV_8UC3, cv::Scalar(90, 90, 90));
  const ModelSet models = cube_model(4);
  PosePrediction p;
  p.class_id = 4;
  p.pose.t = Eigen::Vector3d(0.05, 0.0, 0.8);
  GtObject g;
  g.class_id = 4;
  g.pose.t = Eigen::Vector3d(-0.05, 0.0, 0.8);
  const cv::Mat both = draw_prediction_and_truth(rgb, quarter_k(), {p}, {g}, models);
  EXPECT_EQ(both.cols, 2 * 640 + 4);
  EXPECT_EQ(both.rows, 480 + 24 + 22);
  // Each half shows its own box: the prediction's right of centre, the truth's left of centre.
  const cv::Mat left = both(cv::Rect(0, 24, 640, 480)), right = both(cv::Rect(644, 24, 640, 480));
  EXPECT_GT(near_colour(left(cv::Rect(320, 0, 320, 480)), class_colour(4)),
            near_colour(left(cv::Rect(0, 0, 320, 480)), class_colour(4)));
  EXPECT_GT(near_colour(right(cv::Rect(0, 0, 320, 480)), class_colour(4)),
            near_colour(right(cv::Rect(320, 0, 320, 480)), class_colour(4)));

  const std::vector<cv::Mat> tiles(5, both);
  const cv::Mat sheet = contact_sheet(tiles, {"a", "b", "c", "d", "e"}, 2, 300);
  const int tile_h = static_cast<int>(std::lround(static_cast<double>(both.rows) * 300 / both.cols));
  EXPECT_EQ(sheet.cols, 2 * (300 + 4) + 4);
  EXPECT_EQ(sheet.rows, 3 * (tile_h + 20 + 4) + 4);
  EXPECT_EQ(contact_sheet(tiles, {}, 8, 100).cols, 5 * (100 + 4) + 4) << "no more columns than images";
  EXPECT_THROW(contact_sheet({}, {}, 2, 100), kg::Error);
  EXPECT_NE(kg::test::error_message([&] { contact_sheet(tiles, {"a"}, 2, 100); }).find("1 labels for 5"),
            std::string::npos);
  EXPECT_THROW(contact_sheet({cv::Mat(4, 4, CV_8UC1)}, {}, 1, 10), kg::Error);
}

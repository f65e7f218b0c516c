// The centroid baseline: translation = mean back-projected point of each label's valid-depth pixels,
// identity rotation, one row per class present; hand-computed on a two-object frame.
#include "eval/baseline.h"

#include <gtest/gtest.h>

#include "tiny_root.h"

namespace kg::eval {
namespace {

TEST(Baseline, CentroidOfLabelledDepthPixels) {
  test::TempDir dir("baseline");
  const data::FrameId id{3, 1};
  const data::FramePaths p = data::frame_paths(dir.path, id);
  std::filesystem::create_directories(p.meta.parent_path());
  data::YcbMeta meta;
  meta.cls_indexes = {2, 5};
  meta.poses = {data::Pose34::Zero(), data::Pose34::Zero()};
  meta.K << 500, 0, 80, 0, 500, 60, 0, 0, 1;
  meta.has_intrinsic = true;
  data::write_ycb_meta(p.meta, meta);
  cv::Mat label(120, 160, CV_8UC1, cv::Scalar(0)), depth(120, 160, CV_16UC1, cv::Scalar(0));
  label(cv::Rect(10, 20, 30, 10)).setTo(2);     // u 10..39, v 20..29
  depth(cv::Rect(10, 20, 30, 10)).setTo(8000);  // 0.8 m
  label(cv::Rect(100, 50, 11, 11)).setTo(5);    // u 100..110, v 50..60, depth 1.0 m except a hole
  depth(cv::Rect(100, 50, 11, 11)).setTo(10000);
  depth.at<uint16_t>(50, 100) = 0;         // a hole is ignored
  label(cv::Rect(0, 100, 5, 5)).setTo(7);  // class 7 has no valid depth: no row
  data::write_label_png(p.label, label);
  data::write_depth_png(p.depth, depth);
  data::write_split_list(dir.path / "list.txt", {id}, true);

  const std::vector<BopEstimate> rows = centroid_baseline(dir.path, "list.txt");
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[0].obj_id, 2);
  EXPECT_EQ(rows[0].scene_id, 3);
  EXPECT_EQ(rows[0].im_id, 1);
  EXPECT_TRUE(rows[0].R.isIdentity());
  // Mean u = 24.5, mean v = 24.5 at z = 0.8: x = (24.5 - 80) * 0.8 / 500, y = (24.5 - 60) * 0.8 / 500.
  EXPECT_NEAR(rows[0].t_mm.x(), (24.5 - 80) * 0.8 / 500 * 1000, 1e-3);
  EXPECT_NEAR(rows[0].t_mm.y(), (24.5 - 60) * 0.8 / 500 * 1000, 1e-3);
  EXPECT_NEAR(rows[0].t_mm.z(), 800, 1e-3);
  // Class 5: 120 valid pixels (121 minus the hole at u=100, v=50).
  const double mu = (105.0 * 121 - 100) / 120, mv = (55.0 * 121 - 50) / 120;
  EXPECT_EQ(rows[1].obj_id, 5);
  EXPECT_NEAR(rows[1].t_mm.x(), (mu - 80) / 500 * 1000, 1e-3);
  EXPECT_NEAR(rows[1].t_mm.y(), (mv - 60) / 500 * 1000, 1e-3);
  EXPECT_THROW(centroid_baseline(dir.path, "missing.txt"), kg::Error);
}

}  // namespace
}  // namespace kg::eval

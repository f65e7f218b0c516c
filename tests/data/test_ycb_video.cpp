// YcbVideoDataset on hand-made tiny frames: points, labels, GT projection onto the mask, targets, input
// scale, augmentation determinism and each bad-input message.
#include <set>

#include <gtest/gtest.h>

#include "core/check.h"
#include "data/transforms.h"
#include "data/ycb_video.h"
#include "tiny_dataset.h"

namespace kg::data {
namespace {

namespace fs = std::filesystem;
using testing::TinyScene;

DatasetOptions tiny_options(const fs::path& root) {
  DatasetOptions o;
  o.root = root;
  o.split = "train";
  o.image_size = {64, 48};
  o.num_points = 1024;
  o.min_valid_points = 100;
  return o;
}

std::string error_of(const YcbVideoDataset& ds, size_t i) {
  try {
    ds.get(i);
  } catch (const kg::Error& e) {
    return e.what();
  }
  return "";
}

TEST(YcbVideo, SampleBuffersHaveDocumentedShapesAndValues) {
  const TinyScene sc;
  const auto root = testing::make_tiny_root("ds");
  YcbVideoDataset ds(tiny_options(root));
  ASSERT_EQ(ds.size(), 2u);
  const Sample s = ds.get(0, 42, 0);
  EXPECT_EQ(s.points.size(), 1024u * 9);
  EXPECT_EQ(s.rgb.size(), 3u * 48 * 64);
  EXPECT_EQ(s.valid_depth_pixels, 64 * 48 - 4);  // the 2x2 hole
  EXPECT_EQ(s.filled_depth_pixels, 64 * 48);     // filled by IP-Basic
  const cv::Mat rgb = read_color_png(frame_paths(root, ds.frame(0)).color);
  for (size_t p = 0; p < 1024; p += 97) {
    const int64_t c = s.choose[p];
    const int v = static_cast<int>(c / 64), u = static_cast<int>(c % 64);
    const float* x = &s.points[9 * p];
    // Back-projection with the meta's K and factor_depth.
    EXPECT_NEAR(x[0], (u - sc.cx) * x[2] / sc.fx, 1e-5);
    EXPECT_NEAR(x[1], (v - sc.cy) * x[2] / sc.fy, 1e-5);
    EXPECT_NEAR(x[3], rgb.at<cv::Vec3b>(v, u)[0] / 255.0f, 1e-6);
    const float nn = x[6] * x[6] + x[7] * x[7] + x[8] * x[8];
    EXPECT_TRUE(nn == 0.0f || std::abs(nn - 1.0f) < 1e-4) << nn;
    EXPECT_NEAR(s.rgb[static_cast<size_t>(c)], (rgb.at<cv::Vec3b>(v, u)[0] / 255.0f - 0.485f) / 0.229f, 1e-5);
  }
  EXPECT_EQ(s.tables.n_points[3], 16);
  EXPECT_EQ(s.targets.num_instances, 2);
}

TEST(YcbVideo, GroundTruthPosesProjectModelPointsOntoTheLabelMask) {
  const auto root = testing::make_tiny_root("ds");
  YcbVideoDataset ds(tiny_options(root));
  const RawFrame f = read_raw_frame(root, ds.frame(0), {64, 48});
  for (size_t i = 0; i < f.meta.cls_indexes.size(); ++i) {
    const int cls = f.meta.cls_indexes[i];
    const ObjectModel& m = ds.model(cls);
    const Eigen::Matrix3d R = f.meta.poses[i].leftCols<3>();
    const Eigen::Vector3d t = f.meta.poses[i].col(3);
    int inside = 0, visible = 0;
    for (Eigen::Index k = 0; k < m.points.rows(); ++k) {
      const Eigen::Vector3d q = f.meta.K * (R * m.points.row(k).transpose() + t);
      // Pixel centres: pixel u covers [u - 0.5, u + 0.5).
      const int u = static_cast<int>(std::lround(q.x() / q.z())),
                v = static_cast<int>(std::lround(q.y() / q.z()));
      if (u < 0 || v < 0 || u >= 64 || v >= 48) continue;
      ++visible;
      inside += f.label.at<uint8_t>(v, u) == cls;
    }
    ASSERT_GT(visible, 50) << cls;
    EXPECT_GE(inside, 0.95 * visible) << "class " << cls << ": " << inside << "/" << visible;
  }
}

TEST(YcbVideo, TargetsUseFfb6dSignAndPerPointPoses) {
  const auto root = testing::make_tiny_root("ds");
  YcbVideoDataset ds(tiny_options(root));
  const Sample s = ds.get(1, 3, 0);
  const PoseTargets& t = s.targets;
  EXPECT_EQ(t.cls_ids[0], 2);
  EXPECT_EQ(t.cls_ids[1], 5);
  EXPECT_EQ(t.cls_ids[2], 0);  // padding
  int fg = 0, on_plate = 0;
  for (size_t p = 0; p < 1024; ++p) {
    const int64_t lab = s.labels[p];
    if (lab == 0) {
      EXPECT_EQ(t.inst_idx[p], -1);
      EXPECT_EQ(t.kp_targ_ofst[p * 24], 0.0f);
      continue;
    }
    ++fg;
    const int64_t slot = t.inst_idx[p];
    ASSERT_EQ(t.cls_ids[static_cast<size_t>(slot)], lab);
    for (int k = 0; k < 8; ++k)
      for (int c = 0; c < 3; ++c)
        ASSERT_FLOAT_EQ(t.kp_targ_ofst[p * 24 + k * 3 + c],
                        s.points[9 * p + c] - t.kp_3ds[slot * 24 + k * 3 + c]);
    EXPECT_FLOAT_EQ(t.point_t[p * 3 + 2], t.RTs[slot * 12 + 11]);
    // The point lies on its plate: in the object frame R^T (p - t) has z = 0. IP-Basic's median and
    // bilateral steps (FFB6D uses the filled depth everywhere) blend depths at the plate's edge, so only
    // most points are exact.
    const float* R = &t.point_R[p * 9];
    const float d[3] = {s.points[9 * p] - t.point_t[p * 3], s.points[9 * p + 1] - t.point_t[p * 3 + 1],
                        s.points[9 * p + 2] - t.point_t[p * 3 + 2]};
    on_plate += std::abs(R[2] * d[0] + R[5] * d[1] + R[8] * d[2]) < 2e-3;
  }
  EXPECT_GT(fg, 100);
  EXPECT_GE(on_plate, 0.8 * fg) << on_plate << "/" << fg;
  // kp_3ds = R·kp + t.
  const ObjectModel& m = ds.model(2);
  const Pose34 P = TinyScene::pose(TinyScene{}.objects[0]);
  const Eigen::Vector3d kp = P.leftCols<3>() * m.keypoints.row(3).transpose() + P.col(3);
  EXPECT_NEAR(t.kp_3ds[3 * 3 + 0], kp.x(), 1e-6);
  EXPECT_NEAR(t.kp_3ds[3 * 3 + 2], kp.z(), 1e-6);
}

TEST(YcbVideo, InputScaleScalesImagesAndIntrinsicsConsistently) {
  const TinyScene sc;
  const auto root = testing::make_tiny_root("ds");
  DatasetOptions o = tiny_options(root);
  o.input_scale = 0.5;
  o.num_points = 512;    // 32x24 = 768 pixels
  o.neighbours.k = 4;    // 512 points leave 8 at the last layer
  o.fill_holes = false;  // compare against the raw depth (IP-Basic would blend the plates' edges)
  o.neighbours.ds_rgb_stride = {2, 2, 2, 2};
  o.neighbours.up_rgb_stride = {2, 2, 1};
  YcbVideoDataset ds(o);
  const Sample s = ds.get(0);
  EXPECT_EQ(s.width, 32);
  EXPECT_EQ(s.height, 24);
  EXPECT_DOUBLE_EQ(s.K(0, 0), sc.fx * 0.5);
  EXPECT_DOUBLE_EQ(s.K(1, 2), sc.cy * 0.5);
  // A scaled pixel u' takes source pixel 2u'; its point equals the full-resolution back-projection there.
  const RawFrame f = read_raw_frame(root, ds.frame(0), {64, 48});
  for (size_t p = 0; p < 512; p += 37) {
    const int v = static_cast<int>(s.choose[p] / 32), u = static_cast<int>(s.choose[p] % 32);
    const float z = f.depth.at<uint16_t>(2 * v, 2 * u) / 10000.0f;
    ASSERT_GT(z, 0);  // without filling only valid pixels are sampled
    EXPECT_NEAR(s.points[9 * p + 2], z, 1e-4);
    EXPECT_NEAR(s.points[9 * p], (2 * u - sc.cx) * z / sc.fx, 1e-4);
    EXPECT_NEAR(s.points[9 * p + 1], (2 * v - sc.cy) * z / sc.fy, 1e-4);
    EXPECT_EQ(s.labels[p], f.label.at<uint8_t>(2 * v, 2 * u));
  }
}

TEST(YcbVideo, AugmentationIsSeededAndPastesRealBackgrounds) {
  const auto root = testing::make_tiny_root("ds", 2, 2);
  DatasetOptions o = tiny_options(root);
  o.augment = true;
  YcbVideoDataset ds(o);
  ASSERT_EQ(ds.synthetic_indices().size(), 2u);
  const size_t syn = ds.synthetic_indices()[0];
  const Sample a = ds.get(syn, 11, 2), b = ds.get(syn, 11, 2), c = ds.get(syn, 11, 3);
  EXPECT_EQ(a.rgb, b.rgb);
  EXPECT_EQ(a.points, b.points);
  EXPECT_EQ(a.tables.cld_nei_idx[0].idx, b.tables.cld_nei_idx[0].idx);
  EXPECT_NE(a.rgb, c.rgb);
  // Background paste: a synthetic frame's label-0 pixels take a real frame's colour (object pixels black).
  cv::Mat rgb(2, 2, CV_8UC3, cv::Scalar(9, 9, 9)), depth(2, 2, CV_32FC1, cv::Scalar(0)),
      lab(2, 2, CV_8UC1, cv::Scalar(0));
  lab.at<uint8_t>(0, 0) = 3;
  depth.at<float>(0, 0) = 0.5f;
  cv::Mat brgb(2, 2, CV_8UC3, cv::Scalar(100, 110, 120)), bdepth(2, 2, CV_32FC1, cv::Scalar(0.9f)),
      blab(2, 2, CV_8UC1, cv::Scalar(0));
  blab.at<uint8_t>(1, 1) = 4;
  paste_real_background(rgb, depth, lab, brgb, bdepth, blab);
  EXPECT_EQ(rgb.at<cv::Vec3b>(0, 0), cv::Vec3b(9, 9, 9));        // synthetic object kept
  EXPECT_EQ(rgb.at<cv::Vec3b>(0, 1), cv::Vec3b(100, 110, 120));  // real background
  EXPECT_EQ(rgb.at<cv::Vec3b>(1, 1), cv::Vec3b(0, 0, 0));        // real object blacked out
  EXPECT_EQ(depth.at<float>(0, 0), 0.5f);
  EXPECT_EQ(depth.at<float>(0, 1), 0.9f);
  EXPECT_EQ(depth.at<float>(1, 1), 0.0f);
}

TEST(YcbVideo, ColourNoiseIsSeeded) {
  cv::Mat img(32, 32, CV_8UC3);
  cv::randu(img, 0, 200);
  cv::Mat a = img.clone(), b = img.clone(), c = img.clone();
  Generator ga(5), gb(5), gc(6);
  AugmentOptions o;
  color_jitter(a, o, ga);
  rgb_add_noise(a, ga);
  color_jitter(b, o, gb);
  rgb_add_noise(b, gb);
  color_jitter(c, o, gc);
  rgb_add_noise(c, gc);
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0);
  EXPECT_GT(cv::norm(a, c, cv::NORM_INF), 0);
  EXPECT_GT(cv::norm(a, img, cv::NORM_L1), 0);
}

TEST(YcbVideoBadInput, EachCaseNamesTheFile) {
  TinyScene sc;
  const auto root = testing::make_tiny_root("bad", 6, 0, sc);
  YcbVideoDataset ds(tiny_options(root));
  const FramePaths p0 = frame_paths(root, ds.frame(0)), p1 = frame_paths(root, ds.frame(1)),
                   p2 = frame_paths(root, ds.frame(2)), p3 = frame_paths(root, ds.frame(3)),
                   p4 = frame_paths(root, ds.frame(4));
  // 0: missing depth file.
  fs::remove(p0.depth);
  std::string e = error_of(ds, 0);
  EXPECT_NE(e.find("missing depth image"), std::string::npos) << e;
  EXPECT_NE(e.find("000001-depth.png"), std::string::npos) << e;
  // 1: depth with no valid pixel.
  write_depth_png(p1.depth, cv::Mat(48, 64, CV_16UC1, cv::Scalar(0)));
  e = error_of(ds, 1);
  EXPECT_NE(e.find("has no valid pixel"), std::string::npos) << e;
  EXPECT_NE(e.find("000002-depth.png"), std::string::npos) << e;
  // 2: label class id out of range.
  write_label_png(p2.label, cv::Mat(48, 64, CV_8UC1, cv::Scalar(40)));
  e = error_of(ds, 2);
  EXPECT_NE(e.find("holds class id 40"), std::string::npos) << e;
  EXPECT_NE(e.find("000003-label.png"), std::string::npos) << e;
  // 3: wrong image size.
  write_color_png(p3.color, cv::Mat(10, 10, CV_8UC3, cv::Scalar(1, 1, 1)));
  e = error_of(ds, 3);
  EXPECT_NE(e.find("is 10x10, expected 64x48"), std::string::npos) << e;
  // 4: a class without model files.
  YcbMeta m = read_ycb_meta(p4.meta);
  m.cls_indexes[1] = 9;
  write_ycb_meta(p4.meta, m);
  e = error_of(ds, 4);
  EXPECT_NE(e.find("010_potted_meat_can/points.xyz"), std::string::npos) << e;
  // 5: missing keypoint file (a fresh dataset: models are cached once loaded).
  fs::remove(root / "keypoints" / "006_mustard_bottle_corners.txt");
  YcbVideoDataset ds_fresh(tiny_options(root));
  e = error_of(ds_fresh, 5);
  EXPECT_NE(e.find("006_mustard_bottle_corners.txt"), std::string::npos) << e;
  // Too few valid points.
  DatasetOptions o = tiny_options(root);
  o.min_valid_points = 100000;
  o.frames = {ds.frame(5)};
  fs::copy_file(root / "keypoints" / "006_mustard_bottle_8_kps.txt",
                root / "keypoints" / "006_mustard_bottle_corners.txt");
  YcbVideoDataset ds2(o);
  e = error_of(ds2, 0);
  EXPECT_NE(e.find("fewer than min_valid_points"), std::string::npos) << e;
  // Missing list.
  DatasetOptions o3 = tiny_options(root);
  o3.split = "val";
  try {
    YcbVideoDataset bad(o3);
    ADD_FAILURE() << "no throw";
  } catch (const kg::Error& ex) {
    EXPECT_NE(std::string(ex.what()).find("split \"val\" not found"), std::string::npos) << ex.what();
  }
}

}  // namespace
}  // namespace kg::data

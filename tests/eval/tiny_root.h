// Test helper: a tiny YCB-Video-layout root (meta.mat, points.xyz, colour PNGs, split list) in a fresh temp
// folder, written with the data layer's own writers.
#pragma once

#include <atomic>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <unistd.h>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "core/check.h"
#include "data/image_io.h"
#include "data/object_models.h"
#include "data/ycb_classes.h"
#include "data/ycb_meta.h"
#include "data/ycb_split.h"
#include "eval/pose_metrics.h"
#include "test_util.h"

namespace kg::eval::test {

using kg::test::TempDir;

/// Deterministic model points of a class: a box-ish cloud of `n` points, a few cm across, distinct per class.
inline ModelCloud tiny_model(int cls, int n = 300) {
  ModelCloud m(n, 3);
  for (int i = 0; i < n; ++i) {
    // Low-discrepancy fill, no RNG dependency: Weyl sequence per axis.
    const double a = std::fmod(0.5 + i * 0.7548776662, 1.0), b = std::fmod(0.5 + i * 0.5698402910, 1.0),
                 c = std::fmod(0.5 + i * 0.3819660113, 1.0);
    m.row(i) << (a - 0.5) * (0.04 + 0.002 * cls), (b - 0.5) * 0.06, (c - 0.5) * (0.08 - 0.001 * cls);
  }
  return m;
}

/// The rotation by `deg` degrees about `axis` (any length).
inline Eigen::Matrix3d turn(double deg, const Eigen::Vector3d& axis) {
  return Eigen::AngleAxisd(deg * M_PI / 180.0, axis.normalized()).toRotationMatrix();
}

inline Pose make_pose(double ax, double ay, double az, double angle, const Eigen::Vector3d& t) {
  Pose p;
  p.R = Eigen::AngleAxisd(angle, Eigen::Vector3d(ax, ay, az).normalized()).toRotationMatrix();
  p.t = t;
  return p;
}

struct TinyFrame {
  data::FrameId id;
  std::vector<int> classes;
  std::vector<Pose> poses;
};

/// Frames 0048/000001 (classes 1, 13), 0048/000002 (1, 5, 13), 0050/000007 (5, 20), 0050/000008 (20).
inline std::vector<TinyFrame> tiny_frames() {
  std::vector<TinyFrame> f(4);
  f[0].id = {48, 1};
  f[0].classes = {1, 13};
  f[0].poses = {make_pose(0, 0, 1, 0.3, {0.05, 0.02, 0.8}), make_pose(1, 1, 0, 1.1, {-0.1, 0.03, 0.9})};
  f[1].id = {48, 2};
  f[1].classes = {1, 5, 13};
  f[1].poses = {make_pose(0, 1, 0, 0.4, {0.04, 0.01, 0.8}), make_pose(1, 0, 1, 2.0, {0.12, -0.05, 1.0}),
                make_pose(1, 1, 1, -0.7, {-0.1, 0.02, 0.95})};
  f[2].id = {50, 7};
  f[2].classes = {5, 20};
  f[2].poses = {make_pose(1, 0, 0, 0.9, {0.0, 0.0, 0.7}), make_pose(0, 1, 1, 2.5, {0.1, 0.1, 1.1})};
  f[3].id = {50, 8};
  f[3].classes = {20};
  f[3].poses = {make_pose(0, 0, 1, -1.3, {-0.05, 0.08, 0.85})};
  return f;
}

inline std::vector<int> tiny_classes() { return {1, 5, 13, 20}; }

/// Writes the root: data/NNNN/NNNNNN-{meta.mat,color.png}, models/<class>/points.xyz,
/// keypoints/<class>_{8_kps,corners}.txt, image_sets/keyframe.txt.
inline void write_tiny_root(const std::filesystem::path& root) {
  std::vector<data::FrameId> ids;
  for (const TinyFrame& f : tiny_frames()) {
    data::YcbMeta meta;
    meta.cls_indexes = f.classes;
    for (const Pose& p : f.poses) {
      data::Pose34 rt;
      rt.leftCols<3>() = p.R;
      rt.col(3) = p.t;
      meta.poses.push_back(rt);
    }
    meta.K = data::ycb_default_intrinsics(f.id.sequence);
    meta.has_intrinsic = true;
    const data::FramePaths paths = data::frame_paths(root, f.id);
    std::filesystem::create_directories(paths.meta.parent_path());
    data::write_ycb_meta(paths.meta, meta);
    data::write_color_png(paths.color, cv::Mat(480, 640, CV_8UC3, cv::Scalar(40, 40, 40)));
    ids.push_back(f.id);
  }
  for (int cls : tiny_classes()) {
    const std::filesystem::path dir = root / "models" / std::string(data::ycb_class_name(cls));
    std::filesystem::create_directories(dir);
    const ModelCloud m = tiny_model(cls);
    data::write_xyz_file(dir / "points.xyz", m);
    // FFB6D-style keypoint and corner files (ROOT/keypoints/), for loaders that want a whole ObjectModel.
    std::filesystem::create_directories(root / "keypoints");
    const std::string name(data::ycb_class_name(cls));
    data::write_xyz_file(root / "keypoints" / (name + "_8_kps.txt"), m.topRows(8));
    const Eigen::RowVector3d lo = m.colwise().minCoeff(), hi = m.colwise().maxCoeff();
    data::Points3 corners(8, 3);
    for (int k = 0; k < 8; ++k) {
      corners.row(k) << ((k & 4) ? hi : lo)(0), ((k & 2) ? hi : lo)(1), ((k & 1) ? hi : lo)(2);
    }
    data::write_xyz_file(root / "keypoints" / (name + "_corners.txt"), corners);
  }
  std::filesystem::create_directories(root / "image_sets");
  data::write_split_list(root / "image_sets" / "keyframe.txt", ids, false);
}

}  // namespace kg::eval::test

// Hand-made tiny YCB-layout datasets for the data tests, written with kg_data's own writers.
// Scene: a background plane at z = 1 m and fronto-parallel square plates (model = a 0.2 m grid at z = 0 in
// the object frame, rotated about the optical axis), so depth, labels and poses are exact by construction.
#pragma once

#include <atomic>
#include <cmath>
#include <filesystem>
#include <mutex>
#include <string>
#include <vector>

#include <unistd.h>

#include <opencv2/core.hpp>

#include "data/image_io.h"
#include "data/object_models.h"
#include "data/ycb_classes.h"
#include "data/ycb_meta.h"
#include "data/ycb_split.h"

namespace kg::data::testing {

/// Removes every folder fresh_dir made when the test program exits.
struct TempDirs {
  std::vector<std::filesystem::path> dirs;
  ~TempDirs() {
    std::error_code ec;
    for (const auto& d : dirs) std::filesystem::remove_all(d, ec);
  }
};

inline std::filesystem::path fresh_dir(const std::string& tag) {
  static std::atomic<int> n{0};
  static TempDirs cleanup;
  auto p = std::filesystem::temp_directory_path() /
           ("kg_data_test_" + tag + "_" + std::to_string(::getpid()) + "_" + std::to_string(n++));
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p);
  static std::mutex mu;
  std::lock_guard<std::mutex> lock(mu);
  cleanup.dirs.push_back(p);
  return p;
}

struct TinyObject {
  int cls;
  double angle;  // rotation about the camera z axis (radians)
  double tx, ty, tz;
  double half = 0.1;  // half side of the plate, metres
};

struct TinyScene {
  int width = 64, height = 48;
  double fx = 60, fy = 60, cx = 32, cy = 24;
  double factor = 10000;
  double background_z = 1.0;
  std::vector<TinyObject> objects = {{2, 0.3, -0.12, 0.0, 0.7}, {5, -0.5, 0.14, 0.05, 0.8, 0.08}};
  bool holes = true;  // knock out a few depth pixels (a 2x2 hole and a column stripe)
  Eigen::Matrix3d K() const {
    Eigen::Matrix3d k = Eigen::Matrix3d::Identity();
    k(0, 0) = fx, k(1, 1) = fy, k(0, 2) = cx, k(1, 2) = cy;
    return k;
  }
  static Pose34 pose(const TinyObject& o) {
    Pose34 P = Pose34::Zero();
    P(0, 0) = std::cos(o.angle), P(0, 1) = -std::sin(o.angle);
    P(1, 0) = std::sin(o.angle), P(1, 1) = std::cos(o.angle);
    P(2, 2) = 1;
    P(0, 3) = o.tx, P(1, 3) = o.ty, P(2, 3) = o.tz;
    return P;
  }
};

/// Model of a plate of half side h: an 11x11 grid at z = 0 over [-0.9h, 0.9h]² (inset from the silhouette
/// edge by about a pixel, as surface points of real models are), keypoints, corners of the full plate.
inline void write_plate_model(const std::filesystem::path& root, int cls, double h) {
  Points3 pts(121, 3);
  const double g = 0.9 * h;
  for (int i = 0; i < 11; ++i)
    for (int j = 0; j < 11; ++j) pts.row(i * 11 + j) << -g + 2 * g * i / 10.0, -g + 2 * g * j / 10.0, 0.0;
  const auto dir = root / "models" / std::string(ycb_class_name(cls));
  std::filesystem::create_directories(dir);
  write_xyz_file(dir / "points.xyz", pts);
  Points3 kps(8, 3);
  for (int k = 0; k < 8; ++k) kps.row(k) << h * 0.8 * std::cos(k * 0.785), h * 0.8 * std::sin(k * 0.785), 0.0;
  Points3 corners(8, 3);
  int r = 0;
  for (int a = 0; a < 2; ++a)
    for (int b = 0; b < 2; ++b)
      for (int c = 0; c < 2; ++c) corners.row(r++) << (a ? h : -h), (b ? h : -h), (c ? 0.01 : -0.01);
  std::filesystem::create_directories(root / "keypoints");
  write_xyz_file(root / "keypoints" / (std::string(ycb_class_name(cls)) + "_8_kps.txt"), kps);
  write_xyz_file(root / "keypoints" / (std::string(ycb_class_name(cls)) + "_corners.txt"), corners);
}

/// Writes one frame of `scene` under root; returns its meta.
inline YcbMeta write_tiny_frame(const std::filesystem::path& root, const FrameId& id, const TinyScene& sc,
                                int colour_seed = 0) {
  const FramePaths fp = frame_paths(root, id);
  std::filesystem::create_directories(fp.color.parent_path());
  cv::Mat rgb(sc.height, sc.width, CV_8UC3), depth(sc.height, sc.width, CV_16UC1),
      label(sc.height, sc.width, CV_8UC1);
  for (int v = 0; v < sc.height; ++v)
    for (int u = 0; u < sc.width; ++u) {
      double z = sc.background_z;
      int lab = 0;
      for (const auto& o : sc.objects) {
        // Ray through the pixel meets the plate plane z = tz; object-frame coords by the inverse rotation.
        const double x = (u - sc.cx) * o.tz / sc.fx - o.tx, y = (v - sc.cy) * o.tz / sc.fy - o.ty;
        const double xo = std::cos(o.angle) * x + std::sin(o.angle) * y,
                     yo = -std::sin(o.angle) * x + std::cos(o.angle) * y;
        if (std::abs(xo) <= o.half && std::abs(yo) <= o.half && o.tz < z) z = o.tz, lab = o.cls;
      }
      depth.at<uint16_t>(v, u) = static_cast<uint16_t>(std::lround(z * sc.factor));
      label.at<uint8_t>(v, u) = static_cast<uint8_t>(lab);
      rgb.at<cv::Vec3b>(v, u) =
          cv::Vec3b(static_cast<uint8_t>((u * 4 + colour_seed) % 256),
                    static_cast<uint8_t>((v * 5 + lab * 40) % 256), static_cast<uint8_t>(lab * 10));
    }
  if (sc.holes) {
    for (int v = 20; v < 22; ++v)
      for (int u = 40; u < 42; ++u) depth.at<uint16_t>(v, u) = 0;
  }
  write_color_png(fp.color, rgb);
  write_depth_png(fp.depth, depth);
  write_label_png(fp.label, label);
  YcbMeta m;
  for (const auto& o : sc.objects) {
    m.cls_indexes.push_back(o.cls);
    m.poses.push_back(TinyScene::pose(o));
  }
  m.K = sc.K();
  m.has_intrinsic = true;
  m.factor_depth = sc.factor;
  write_ycb_meta(fp.meta, m);
  return m;
}

/// A root with `n_real` real frames in sequence 0001 and `n_syn` synthetic frames, models for the scene's
/// classes and the split lists image_sets/train.txt and train_data_list.txt (all frames).
inline std::filesystem::path make_tiny_root(const std::string& tag, int n_real = 2, int n_syn = 0,
                                            const TinyScene& sc = {}) {
  const auto root = fresh_dir(tag);
  for (const auto& o : sc.objects) write_plate_model(root, o.cls, o.half);
  std::vector<FrameId> ids;
  for (int i = 0; i < n_real; ++i) ids.push_back({1, i + 1});
  for (int i = 0; i < n_syn; ++i) ids.push_back({-1, i});
  int seed = 0;
  for (const auto& id : ids) write_tiny_frame(root, id, sc, seed += 17);
  std::filesystem::create_directories(root / "image_sets");
  write_split_list(root / "image_sets" / "train.txt", ids, false);
  write_split_list(root / "train_data_list.txt", ids, true);
  return root;
}

}  // namespace kg::data::testing

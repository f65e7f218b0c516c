// The preprocessing chain of YcbVideoDataset::load (data/ycb_video.cpp) for a frame without ground truth.
// Kept step for step in the same order as there, so a frame preprocessed here and the same frame read from a
// dataset root give the same Sample inputs (tests/eval/test_infer.cpp checks this).
#include "eval/frame_preprocess.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "core/check.h"
#include "data/depth_fill.h"
#include "data/image_io.h"
#include "data/normals.h"
#include "data/pointcloud.h"
#include "data/targets.h"

namespace kg::eval {

namespace fs = std::filesystem;

RgbdImages read_rgbd_images(const fs::path& color, const fs::path& depth) {
  RgbdImages im;
  im.color_path = color;
  im.depth_path = depth;
  data::check_frame_sizes(color, depth);  // headers only: a wrong size names both files
  im.rgb = data::read_color_png(color);
  // read_depth_png names the file and says "16-bit single-channel" when the type is wrong, and compares
  // the size with the colour image's.
  im.depth = data::read_depth_png(depth, {im.rgb.cols, im.rgb.rows});
  return im;
}

Eigen::Matrix3d parse_intrinsics(const std::string& text) {
  std::vector<double> v;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    size_t pos = 0;
    double x = 0;
    bool ok = true;
    try {
      x = std::stod(item, &pos);
    } catch (const std::exception&) {
      ok = false;
    }
    if (ok) ok = item.find_first_not_of(" \t", pos) == std::string::npos && std::isfinite(x);
    KG_CHECK(ok, "--intrinsics '", text, "': '", item, "' is not a number; expected fx,fy,cx,cy in pixels");
    v.push_back(x);
  }
  KG_CHECK(v.size() == 4, "--intrinsics '", text, "': expected 4 comma-separated numbers fx,fy,cx,cy, got ",
           v.size());
  KG_CHECK(v[0] > 0 && v[1] > 0, "--intrinsics '", text, "': fx and fy must be > 0");
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  K(0, 0) = v[0];
  K(1, 1) = v[1];
  K(0, 2) = v[2];
  K(1, 2) = v[3];
  return K;
}

namespace {

// The size YcbVideoDataset::load resizes to (lround of the scaled size, at least 1).
int scaled(int n, double s) { return std::max(1, static_cast<int>(std::lround(n * s))); }

}  // namespace

double fit_input_scale(int width, int height, int64_t net_width, int64_t net_height, double configured,
                       const std::string& what) {
  if (configured > 0 && configured <= 1 && scaled(width, configured) == net_width &&
      scaled(height, configured) == net_height)
    return configured;
  const double s = double(net_width) / width;
  if (s <= 1 && scaled(width, s) == net_width && scaled(height, s) == net_height) return s;
  const double inv = configured > 0 ? 1.0 / configured : 1.0;
  KG_FAIL(what, " is ", width, "x", height, " (width x height); the model takes ", net_width, "x", net_height,
          " inputs, so expected ", std::lround(net_width * inv), "x", std::lround(net_height * inv),
          " (its data.input_scale ", configured,
          ") or any larger image of the same aspect ratio (kgpose_infer ",
          "--crop center cuts a frame to that aspect ratio)");
}

CropRect centre_crop_to_aspect(int width, int height, int64_t net_width, int64_t net_height) {
  KG_CHECK(width > 0 && height > 0 && net_width > 0 && net_height > 0,
           "centre_crop_to_aspect: sizes must be > 0, got ", width, "x", height, " and ", net_width, "x",
           net_height);
  CropRect r{0, 0, width, height};
  const auto w_for_h = static_cast<int>(std::lround(double(height) * double(net_width) / double(net_height)));
  if (w_for_h < width) {
    r.width = std::max(1, w_for_h);
  } else {
    const auto h_for_w =
        static_cast<int>(std::lround(double(width) * double(net_height) / double(net_width)));
    r.height = std::max(1, std::min(height, h_for_w));
  }
  r.x = (width - r.width) / 2;
  r.y = (height - r.height) / 2;
  return r;
}

RgbdImages crop_images(const RgbdImages& images, const CropRect& r) {
  KG_CHECK(r.x >= 0 && r.y >= 0 && r.width > 0 && r.height > 0 && r.x + r.width <= images.rgb.cols &&
               r.y + r.height <= images.rgb.rows,
           "crop ", r.width, "x", r.height, " at (", r.x, ", ", r.y, ") does not fit the ", images.rgb.cols,
           "x", images.rgb.rows, " image ", images.color_path.string());
  RgbdImages out = images;
  const cv::Rect roi(r.x, r.y, r.width, r.height);
  out.rgb = images.rgb(roi).clone();  // continuous copies: the preprocessing reads rows as one array
  out.depth = images.depth(roi).clone();
  return out;
}

Eigen::Matrix3d crop_intrinsics(const Eigen::Matrix3d& K, const CropRect& r) {
  Eigen::Matrix3d out = K;
  out(0, 2) -= r.x;
  out(1, 2) -= r.y;
  return out;
}

data::Sample preprocess_rgbd(const RgbdImages& images, const Eigen::Matrix3d& K_in, double depth_scale,
                             const data::DatasetOptions& opt, Generator& gen) {
  KG_CHECK(depth_scale > 0 && std::isfinite(depth_scale),
           "depth scale must be > 0 (raw units per metre), got ", depth_scale);
  KG_CHECK(images.rgb.type() == CV_8UC3, "colour image ", images.color_path, " must be 8-bit RGB");
  KG_CHECK(images.depth.type() == CV_16UC1, "depth image ", images.depth_path,
           " must be 16-bit single-channel");
  KG_CHECK(images.rgb.size() == images.depth.size(), "depth image ", images.depth_path, " is ",
           images.depth.cols, "x", images.depth.rows, ", expected the colour image's size ", images.rgb.cols,
           "x", images.rgb.rows);
  KG_CHECK(opt.input_scale > 0 && opt.input_scale <= 1, "input scale must be in (0, 1], got ",
           opt.input_scale);
  data::Sample s = data::preprocess_frame(images.rgb, data::depth_to_metres(images.depth, depth_scale),
                                          cv::Mat(), K_in, opt, gen, images.depth_path.string());
  s.factor_depth = depth_scale;
  // No objects: zero instance slots, every point background (the layout collate and batch_to_tensors expect).
  s.targets =
      data::build_pose_targets(data::YcbMeta{}, std::vector<const data::ObjectModel*>{}, s.points.data(), 9,
                               s.labels.data(), opt.num_points, opt.max_instances);
  return s;
}

}  // namespace kg::eval

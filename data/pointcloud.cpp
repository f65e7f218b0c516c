// Back-projection, valid-pixel sampling and strided xyz maps.
#include "data/pointcloud.h"

#include <algorithm>
#include <cstdio>
#include <limits>
#include <string>

#include "core/check.h"

namespace kg::data {

cv::Mat depth_to_metres(const cv::Mat& depth_raw, double factor_depth) {
  KG_CHECK(depth_raw.type() == CV_16UC1, "depth_to_metres: expected CV_16UC1, got type ", depth_raw.type());
  KG_CHECK(factor_depth > 0, "depth_to_metres: factor_depth must be > 0, got ", factor_depth);
  cv::Mat m;
  depth_raw.convertTo(m, CV_32FC1, 1.0 / factor_depth);
  return m;
}

cv::Mat backproject(const cv::Mat& depth_m, const Eigen::Matrix3d& K) {
  KG_CHECK(depth_m.type() == CV_32FC1, "backproject: expected CV_32FC1 metres, got type ", depth_m.type());
  const double fx = K(0, 0), fy = K(1, 1), cx = K(0, 2), cy = K(1, 2);
  cv::Mat xyz(depth_m.size(), CV_32FC3);
  for (int v = 0; v < depth_m.rows; ++v) {
    const float* d = depth_m.ptr<float>(v);
    cv::Vec3f* o = xyz.ptr<cv::Vec3f>(v);
    for (int u = 0; u < depth_m.cols; ++u) {
      const double z = d[u];
      if (z <= 1e-8) {
        o[u] = cv::Vec3f(0, 0, 0);
        continue;
      }
      o[u] = cv::Vec3f(static_cast<float>((u - cx) * z / fx), static_cast<float>((v - cy) * z / fy),
                       static_cast<float>(z));
    }
  }
  return xyz;
}

int64_t count_valid_depth(const cv::Mat& depth_m) {
  int64_t n = 0;
  for (int v = 0; v < depth_m.rows; ++v) {
    const float* d = depth_m.ptr<float>(v);
    for (int u = 0; u < depth_m.cols; ++u) n += d[u] > 1e-6f;
  }
  return n;
}

double median_valid_depth(const cv::Mat& depth_m) {
  std::vector<float> v;
  v.reserve(static_cast<size_t>(depth_m.total()));
  for (int r = 0; r < depth_m.rows; ++r) {
    const float* d = depth_m.ptr<float>(r);
    for (int u = 0; u < depth_m.cols; ++u)
      if (d[u] > 1e-6f) v.push_back(d[u]);
  }
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

std::string depth_scale_warning(double median_m, double depth_scale) {
  if (!(median_m < kPlausibleDepthMin || median_m > kPlausibleDepthMax)) return "";
  char scale[64] = "";
  if (depth_scale > 0) std::snprintf(scale, sizeof(scale), " at a depth scale of %g", depth_scale);
  char buf[320];
  std::snprintf(
      buf, sizeof(buf),
      "the median depth is %.3g m%s: if that is not the scene's distance, the depth scale is wrong "
      "(YCB-Video PNGs: 10000 raw units per metre, the meta file's factor_depth; RealSense / Kinect "
      "millimetre PNGs: 1000)",
      median_m, scale);
  return buf;
}

std::vector<int64_t> sample_pixels(const cv::Mat& depth_m, int64_t n_points, Generator& gen) {
  KG_CHECK(n_points > 0, "sample_pixels: n_points must be > 0");
  std::vector<int64_t> valid;
  valid.reserve(static_cast<size_t>(depth_m.total()));
  for (int v = 0; v < depth_m.rows; ++v) {
    const float* d = depth_m.ptr<float>(v);
    for (int u = 0; u < depth_m.cols; ++u)
      if (d[u] > 1e-6f) valid.push_back(int64_t(v) * depth_m.cols + u);
  }
  KG_CHECK(!valid.empty(), "depth image has no valid pixel");
  std::vector<int64_t> choose;
  if (static_cast<int64_t>(valid.size()) > n_points) {
    // A random subset that keeps the raster order (FFB6D masks then takes nonzero()).
    std::vector<uint8_t> keep(valid.size(), 0);
    std::fill(keep.begin(), keep.begin() + n_points, 1);
    shuffle(keep.begin(), keep.end(), gen);
    choose.reserve(static_cast<size_t>(n_points));
    for (size_t i = 0; i < valid.size(); ++i)
      if (keep[i]) choose.push_back(valid[i]);
  } else {
    choose.resize(static_cast<size_t>(n_points));
    for (int64_t i = 0; i < n_points; ++i)
      choose[static_cast<size_t>(i)] = valid[static_cast<size_t>(i) % valid.size()];
  }
  shuffle(choose.begin(), choose.end(), gen);
  return choose;
}

std::vector<float> xyz_pyramid_level(const cv::Mat& xyz, int stride) {
  KG_CHECK(xyz.type() == CV_32FC3 && stride >= 1, "xyz_pyramid_level: expected CV_32FC3 and stride >= 1");
  const int h = xyz.rows / stride, w = xyz.cols / stride;
  std::vector<float> out(static_cast<size_t>(h) * w * 3);
  size_t o = 0;
  for (int i = 0; i < h; ++i) {
    const cv::Vec3f* row = xyz.ptr<cv::Vec3f>(i * stride);
    for (int j = 0; j < w; ++j, o += 3) {
      const cv::Vec3f p = row[j * stride];
      out[o] = p[0], out[o + 1] = p[1], out[o + 2] = p[2];
    }
  }
  return out;
}

}  // namespace kg::data

// Per-pixel surface normals from a depth map (normalSpeed-style ring least squares; facts.md §2.3).
#pragma once

#include <opencv2/core/mat.hpp>

namespace kg::data {

struct NormalOptions {
  int ring = 5;                  ///< neighbours sampled on a ring at ±ring pixels (8 of them)
  double max_depth = 2.0;        ///< metres; deeper pixels get normal 0 (normalSpeed: 2000 mm)
  double max_difference = 0.02;  ///< metres; neighbours with |Δd| ≥ this are ignored (normalSpeed: 20 mm)
  /// normalSpeed drops the (u-cx)·∂z/∂u + (v-cy)·∂z/∂v terms of the perspective normal; true reproduces
  /// that approximation, false (default) uses the exact normal of the back-projected surface.
  bool normalspeed_approx = false;
  bool median = true;  ///< 3×3 median per channel afterwards
};

/// Normals of the surface seen in `depth_m` (CV_32FC1 metres) with intrinsics fx, fy, cx, cy (pixels).
/// Returns CV_32FC3 unit normals (camera frame), oriented towards the camera (n·p ≤ 0); 0 where the depth
/// is missing or too deep, the fit is degenerate, and in a border of `ring` pixels.
/// Throws kg::Error on a wrong type or ring < 1.
cv::Mat compute_normals(const cv::Mat& depth_m, double fx, double fy, double cx, double cy,
                        const NormalOptions& opt = {});

}  // namespace kg::data

// IP-Basic multiscale depth hole filling (Ku et al. 2018, as FFB6D's depth_map_utils_ycb; facts.md §2.3).
// Operates on metric depth; does not back-project.
#pragma once

#include <opencv2/core/mat.hpp>

namespace kg::data {

struct DepthFillOptions {
  double max_depth = 3.0;    ///< metres; depths are inverted as max_depth - d (deeper goes negative)
  bool extrapolate = false;  ///< extend the top valid pixel of each column upwards
  bool bilateral = true;     ///< final bilateral blur (d=5, sigma colour 0.5, space 2.0); else none
};

/// Fills holes in `depth_m` (CV_32FC1, metres, 0 = missing) and returns a new CV_32FC1 map in metres.
/// Pixels at or below 0.01 m count as missing. Pixels above each column's first valid pixel stay empty
/// unless extrapolate is set. Throws kg::Error when the type is not CV_32FC1.
cv::Mat fill_depth_multiscale(const cv::Mat& depth_m, const DepthFillOptions& opt = {});

}  // namespace kg::data

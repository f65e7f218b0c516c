// Depth back-projection to an xyz map and the choice of the N sampled pixels (facts.md §2.3 steps 4-5).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core/mat.hpp>

#include "core/random.h"

namespace kg::data {

/// Raw depth (CV_16UC1) to metres (CV_32FC1): value / factor_depth. Throws kg::Error on a wrong type or a
/// non-positive factor.
cv::Mat depth_to_metres(const cv::Mat& depth_raw, double factor_depth);

/// Back-projects metric depth (CV_32FC1) with K: z = d, x = (u - cx)·z/fx, y = (v - cy)·z/fy (u = column,
/// v = row). Returns CV_32FC3 xyz in metres; pixels with z ≤ 1e-8 are (0, 0, 0).
cv::Mat backproject(const cv::Mat& depth_m, const Eigen::Matrix3d& K);

/// Number of pixels with depth > 1e-6 m.
int64_t count_valid_depth(const cv::Mat& depth_m);

/// Median depth in metres of the pixels with depth > 1e-6 m (the upper median), NaN when there is none. For
/// diagnostics: a median far from the scene's distance means a wrong depth scale.
double median_valid_depth(const cv::Mat& depth_m);

/// Median depths outside [kPlausibleDepthMin, kPlausibleDepthMax] m are taken for a wrong depth scale
/// (YCB-Video scenes lie at about 0.5-1.5 m, depth cameras see little closer than 0.2 m, hole filling drops
/// depths beyond 3 m).
constexpr double kPlausibleDepthMin = 0.2, kPlausibleDepthMax = 3.0;
/// For a median valid depth outside that range, a warning that states it (and the depth scale, raw units per
/// metre, when depth_scale > 0) and names the usual scales; else (and for NaN, no valid depth) "".
std::string depth_scale_warning(double median_m, double depth_scale);

/// Chooses n_points flat pixel indices (v·W + u) among pixels with depth > 1e-6 m, FFB6D-style: a random
/// subset when there are more valid pixels than n_points, wrap-around repetition (numpy pad 'wrap') when
/// fewer, then one more shuffle. Throws kg::Error when there is no valid pixel.
std::vector<int64_t> sample_pixels(const cv::Mat& depth_m, int64_t n_points, Generator& gen);

/// Subsamples an xyz map at stride s keeping the top-left pixel of each s×s block: (H/s·W/s, 3) row-major
/// floats, zero-depth pixels included as (0,0,0) (facts.md §2.4).
std::vector<float> xyz_pyramid_level(const cv::Mat& xyz, int stride);

}  // namespace kg::data

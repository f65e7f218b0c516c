// Sample (one preprocessed frame) and Batch (B stacked samples): plain contiguous buffers, no Tensor.
// The trainer wraps these buffers as tensors; every shape below is row-major.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "data/neighbours.h"
#include "data/targets.h"
#include "data/ycb_split.h"

namespace kg::data {

/// ImageNet mean / std (RGB) used to normalise the image input (design.md: FFB6D feeds raw 0–255).
inline constexpr float kImagenetMean[3] = {0.485f, 0.456f, 0.406f};
inline constexpr float kImagenetStd[3] = {0.229f, 0.224f, 0.225f};

/// One frame after preprocessing. H, W are the (possibly scaled) image size, N the number of points.
struct Sample {
  FrameId id;
  int64_t height = 0, width = 0, num_points = 0;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();  ///< intrinsics of the (scaled) image
  double factor_depth = 0;
  int64_t valid_depth_pixels = 0;   ///< pixels with depth > 0 before hole filling
  int64_t filled_depth_pixels = 0;  ///< pixels with depth > 1e-6 m after hole filling
  std::vector<float> rgb;           ///< (3, H, W): (c/255 − mean)/std, ImageNet mean/std
  std::vector<int64_t> rgb_labels;  ///< (H, W) class id per pixel
  std::vector<float> points;        ///< (N, 9): x y z (m), r g b (/255), nx ny nz
  std::vector<int64_t> choose;      ///< (N) flat pixel index v·W + u of each point
  std::vector<int64_t> labels;      ///< (N) class id of each point (0 = background)
  /// With DatasetOptions::dense_pixels only, else empty: every pixel with measured depth as a point, (H·W, 9)
  /// as `points` but with the xyz of the measured depth, not the hole-filled (and blurred) one (zeros
  /// elsewhere), and the nearest of the N sampled points of each such pixel, (H·W), −1 elsewhere. A sampled
  /// point's own measured pixel has that point (its pixel is choose[n]).
  std::vector<float> dense_points;
  std::vector<int64_t> dense_nearest;
  NeighbourTables tables;  ///< see neighbours.h
  PoseTargets targets;     ///< see targets.h
};

/// B samples stacked along a new leading dimension: every buffer of Sample becomes (B, ...) (index tables
/// keep their per-sample rows/cols; their idx holds B·rows·cols entries). K is (B, 3, 3) row-major.
/// targets.num_instances is the sum over the batch.
struct Batch {
  int64_t size = 0;
  std::vector<FrameId> ids;
  int64_t height = 0, width = 0, num_points = 0;
  std::vector<double> K;
  Sample data;  ///< fields with the leading B (data.id, data.K unused)
};

/// Stacks samples (all with equal H, W, N and table shapes); throws kg::Error naming the first mismatching
/// frame otherwise, or when samples is empty.
Batch collate(std::vector<Sample>&& samples);

}  // namespace kg::data

// Depth-sensor model for synthetic frames: axial noise growing with distance, dropouts at grazing angles and
// depth edges, random holes, a maximum range, and quantisation to the 16-bit PNG units (factor_depth).
#pragma once

#include <vector>

#include <opencv2/core/mat.hpp>

#include "core/random.h"

namespace kg::data::synth {

struct DepthSensorModel {
  /// Axial noise sigma(z) = a + b (z - z0)^2 metres (the Kinect-style fit of Nguyen et al. 2012), truncated
  /// at ±max_sigmas·sigma so that every surviving pixel is within that bound of the true surface.
  double sigma_a = 0.0012, sigma_b = 0.0019, sigma_z0 = 0.4;
  double max_sigmas = 3.0;
  /// Pixels whose |cos(normal, ray)| is below grazing_cos are dropped with probability rising to 0.9.
  double grazing_cos = 0.2;
  /// Pixels next to a depth step larger than edge_step (m) are dropped with probability edge_drop.
  double edge_step = 0.03, edge_drop = 0.5;
  /// Up to max_holes elliptic holes per frame, radii 2..hole_radius pixels (scaled with image width / 640).
  int max_holes = 6;
  double hole_radius = 10.0;
  /// Returns beyond max_range (m) read 0, as on a real sensor.
  double max_range = 3.0;
  double factor_depth = 10000.0;

  double sigma(double z) const { return sigma_a + sigma_b * (z - sigma_z0) * (z - sigma_z0); }
  /// Largest |measured - true| depth (m) of a valid pixel: the noise bound plus half a quantisation step.
  double max_error(double z) const { return max_sigmas * sigma(z) + 0.5 / factor_depth; }
};

/// Simulates the sensor: depth (H×W metres, 0 = no surface) and cos_incidence (H×W, |cos| of the angle
/// between surface normal and viewing ray) → CV_16UC1 in factor_depth units, 0 = no reading. The draws
/// come from `gen` in a fixed order, so the output depends only on the inputs and gen's state.
cv::Mat simulate_depth(const std::vector<float>& depth, const std::vector<float>& cos_incidence, int width,
                       int height, const DepthSensorModel& model, Generator& gen);

}  // namespace kg::data::synth

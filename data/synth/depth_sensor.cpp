// Depth-sensor simulation: truncated axial noise, grazing/edge dropouts, holes, range limit, quantisation.
#include "data/synth/depth_sensor.h"

#include <algorithm>
#include <cmath>

#include "core/check.h"

namespace kg::data::synth {

cv::Mat simulate_depth(const std::vector<float>& depth, const std::vector<float>& cos_incidence, int width,
                       int height, const DepthSensorModel& model, Generator& gen) {
  const size_t n = static_cast<size_t>(width) * height;
  KG_CHECK(depth.size() == n && cos_incidence.size() == n, "simulate_depth: expected ", n, " pixels, got ",
           depth.size(), " depths and ", cos_incidence.size(), " cosines");
  std::vector<uint8_t> keep(n, 1);
  for (size_t p = 0; p < n; ++p)
    if (depth[p] <= 0.f || depth[p] > model.max_range) keep[p] = 0;
  // Edge dropouts: a pixel on either side of a depth step (mixed/flying pixels on a real sensor).
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      const size_t p = static_cast<size_t>(y) * width + x;
      const float z = depth[p];
      bool edge = false;
      if (z > 0.f) {
        const int nx[4] = {x - 1, x + 1, x, x};
        const int ny[4] = {y, y, y - 1, y + 1};
        for (int k = 0; k < 4 && !edge; ++k) {
          if (nx[k] < 0 || ny[k] < 0 || nx[k] >= width || ny[k] >= height) continue;
          const float zn = depth[static_cast<size_t>(ny[k]) * width + nx[k]];
          edge = zn <= 0.f || std::abs(zn - z) > model.edge_step;
        }
      }
      // One draw per pixel whatever the branch, so the stream does not depend on the scene content.
      const double r = gen.uniform();
      if (edge && r < model.edge_drop) keep[p] = 0;
      const double c = cos_incidence[p];
      if (c < model.grazing_cos && r < 0.9 * (model.grazing_cos - c) / model.grazing_cos) keep[p] = 0;
    }
  // Random elliptic holes (IR speckle failures, dark or specular patches).
  const int holes = static_cast<int>(gen.randint(static_cast<uint64_t>(model.max_holes) + 1));
  const double scale = width / 640.0;
  for (int h = 0; h < holes; ++h) {
    const double cx = gen.uniform(0, width), cy = gen.uniform(0, height);
    const double rx = scale * gen.uniform(2, model.hole_radius),
                 ry = scale * gen.uniform(2, model.hole_radius);
    for (int y = std::max(0, static_cast<int>(cy - ry)); y <= std::min(height - 1, static_cast<int>(cy + ry));
         ++y)
      for (int x = std::max(0, static_cast<int>(cx - rx));
           x <= std::min(width - 1, static_cast<int>(cx + rx)); ++x) {
        const double dx = (x - cx) / rx, dy = (y - cy) / ry;
        if (dx * dx + dy * dy <= 1.0) keep[static_cast<size_t>(y) * width + x] = 0;
      }
  }
  cv::Mat out(height, width, CV_16UC1, cv::Scalar(0));
  for (int y = 0; y < height; ++y) {
    uint16_t* row = out.ptr<uint16_t>(y);
    for (int x = 0; x < width; ++x) {
      const size_t p = static_cast<size_t>(y) * width + x;
      const double e = std::clamp(gen.normal(), -model.max_sigmas, model.max_sigmas);
      if (!keep[p]) continue;
      const double z = depth[p] + e * model.sigma(depth[p]);
      row[x] = static_cast<uint16_t>(std::clamp(std::lround(z * model.factor_depth), 1L, 65535L));
    }
  }
  return out;
}

}  // namespace kg::data::synth

// Ring least-squares depth gradient -> perspective normal.
#include "data/normals.h"

#include <cmath>

#include <opencv2/imgproc.hpp>

#include "core/check.h"

namespace kg::data {

cv::Mat compute_normals(const cv::Mat& depth_m, double fx, double fy, double cx, double cy,
                        const NormalOptions& opt) {
  KG_CHECK(depth_m.type() == CV_32FC1, "compute_normals: expected CV_32FC1 metres, got type ",
           depth_m.type());
  KG_CHECK(opt.ring >= 1, "compute_normals: ring must be >= 1, got ", opt.ring);
  const int H = depth_m.rows, W = depth_m.cols, k = opt.ring;
  cv::Mat n = cv::Mat::zeros(H, W, CV_32FC3);
  const int du[8] = {-k, 0, k, -k, k, -k, 0, k};
  const int dv[8] = {-k, -k, -k, 0, 0, k, k, k};
  const float maxd = static_cast<float>(opt.max_depth), maxdiff = static_cast<float>(opt.max_difference);
  for (int v = k; v < H - k; ++v) {
    const float* row = depth_m.ptr<float>(v);
    const float* rows[3] = {depth_m.ptr<float>(v - k), row, depth_m.ptr<float>(v + k)};
    cv::Vec3f* out = n.ptr<cv::Vec3f>(v);
    for (int u = k; u < W - k; ++u) {
      const float d = row[u];
      if (!(d > 1e-6f) || d >= maxd) continue;
      // Least squares for dz = gx·du + gy·dv over the usable ring neighbours.
      double suu = 0, suv = 0, svv = 0, suz = 0, svz = 0;
      for (int j = 0; j < 8; ++j) {
        const float dn = rows[dv[j] / k + 1][u + du[j]];
        if (!(dn > 1e-6f)) continue;
        const float dz = dn - d;
        if (std::fabs(dz) >= maxdiff) continue;
        suu += du[j] * du[j];
        suv += du[j] * dv[j];
        svv += dv[j] * dv[j];
        suz += du[j] * double(dz);
        svz += dv[j] * double(dz);
      }
      const double det = suu * svv - suv * suv;
      if (det < 1e-9) continue;  // fewer than two independent directions
      const double gx = (svv * suz - suv * svz) / det, gy = (suu * svz - suv * suz) / det;
      // Normal of P(u,v) = ((u-cx)z/fx, (v-cy)z/fy, z): ∝ (fx·z_u, fy·z_v, -(z + (u-cx)z_u + (v-cy)z_v)).
      double nx = fx * gx, ny = fy * gy;
      double nz = opt.normalspeed_approx ? -d : -(d + (u - cx) * gx + (v - cy) * gy);
      const double len = std::sqrt(nx * nx + ny * ny + nz * nz);
      if (!(len > 0)) continue;
      nx /= len, ny /= len, nz /= len;
      // Face the camera: the viewing ray to the point is p itself.
      const double px = (u - cx) / fx, py = (v - cy) / fy;
      if (nx * px + ny * py + nz > 0) nx = -nx, ny = -ny, nz = -nz;
      out[u] = cv::Vec3f(static_cast<float>(nx), static_cast<float>(ny), static_cast<float>(nz));
    }
  }
  if (opt.median) {
    cv::Mat m;
    cv::medianBlur(n, m, 3);
    // The per-channel median leaves non-unit vectors; renormalise (zero stays zero).
    for (int v = 0; v < H; ++v) {
      cv::Vec3f* p = m.ptr<cv::Vec3f>(v);
      for (int u = 0; u < W; ++u) {
        const float len = std::sqrt(p[u].dot(p[u]));
        p[u] = len > 1e-6f ? p[u] / len : cv::Vec3f(0, 0, 0);
      }
    }
    n = m;
  }
  return n;
}

}  // namespace kg::data

// SIFT-FPS keypoints: sphere views → our rasteriser → OpenCV SIFT → z-buffer back-projection → FPS.
#include "data/synth/keypoints.h"

#include <algorithm>
#include <cmath>

#include <opencv2/features2d.hpp>

#include "core/check.h"
#include "core/random.h"
#include "data/synth/mesh_io.h"
#include "data/synth/rasterizer.h"

namespace kg::data::synth {

namespace fs = std::filesystem;

Points3 bbox_corners(const TexturedMesh& mesh) {
  const Eigen::AlignedBox3f b = mesh.bounds();
  Points3 c(8, 3);
  int i = 0;
  for (int ix = 0; ix < 2; ++ix)
    for (int iy = 0; iy < 2; ++iy)
      for (int iz = 0; iz < 2; ++iz, ++i)
        c.row(i) << (ix ? b.max().x() : b.min().x()), (iy ? b.max().y() : b.min().y()),
            (iz ? b.max().z() : b.min().z());
  return c;
}

std::vector<int> farthest_point_sampling(const Points3& pts, int k, int first) {
  const int n = static_cast<int>(pts.rows());
  KG_CHECK(k >= 1 && k <= n, "farthest_point_sampling: asked for ", k, " of ", n, " points");
  KG_CHECK(first >= 0 && first < n, "farthest_point_sampling: first index ", first, " out of range");
  std::vector<double> d(n, 1e300);
  std::vector<int> out{first};
  for (int s = 1; s < k; ++s) {
    const Eigen::RowVector3d last = pts.row(out.back());
    int best = 0;
    for (int i = 0; i < n; ++i) {
      d[i] = std::min(d[i], (pts.row(i) - last).squaredNorm());
      if (d[i] > d[best]) best = i;  // ties: lowest index, so the result is deterministic
    }
    out.push_back(best);
  }
  return out;
}

Points3 sift_points_3d(const TexturedMesh& mesh, const KeypointOptions& opt, int* views_used) {
  const Eigen::AlignedBox3f bb = mesh.bounds();
  const Eigen::Vector3d centre = bb.center().cast<double>();
  const double r = 0.5 * bb.diagonal().norm();
  const double dist = r / 0.035 * 0.18;
  PinholeCamera cam;
  cam.fx = cam.fy = opt.focal;
  cam.cx = opt.width / 2.0;
  cam.cy = opt.height / 2.0;
  cam.width = opt.width;
  cam.height = opt.height;
  cv::Ptr<cv::SIFT> sift = cv::SIFT::create();
  std::vector<Eigen::Vector3d> pooled;
  int used = 0;
  const double pi = 3.14159265358979;
  for (int a = 0; a < opt.n_polar; ++a)
    for (int b = 0; b < opt.n_azimuth; ++b) {
      const double theta = 0.1 + (pi - 0.1) * a / opt.n_polar, phi = 2 * pi * b / opt.n_azimuth;
      const Eigen::Vector3d eye =
          centre + dist * Eigen::Vector3d(std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi),
                                          std::cos(theta));
      const Eigen::Vector3d f = (centre - eye).normalized();
      Eigen::Vector3d up = Eigen::Vector3d::UnitZ();
      if (std::abs(f.dot(up)) > 0.99) up = Eigen::Vector3d::UnitY();
      const Eigen::Vector3d right = f.cross(up).normalized(), down = f.cross(right);
      Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
      T.linear().row(0) = right.transpose();
      T.linear().row(1) = down.transpose();
      T.linear().row(2) = f.transpose();
      T.translation() = -T.linear() * eye;
      const std::vector<DrawItem> items = {{&mesh, T.cast<float>(), 0}};
      GBuffer gb;
      rasterize(cam, items, gb, 0.001f);
      const int fg =
          static_cast<int>(std::count_if(gb.item.begin(), gb.item.end(), [](int v) { return v >= 0; }));
      if (fg < opt.min_foreground) continue;
      ++used;
      Lighting light;  // head light
      light.to_light = Eigen::Vector3f(0.3f, -0.4f, -1.f).normalized();
      light.ambient = 0.4f;
      light.diffuse = 0.6f;
      light.specular = 0.f;
      std::vector<float> rgb;
      shade(cam, items, gb, light, Eigen::Vector3f::Zero(), rgb);
      cv::Mat grey(opt.height, opt.width, CV_8UC1);
      int x0 = opt.width, y0 = opt.height, x1 = -1, y1 = -1;
      for (int p = 0; p < opt.width * opt.height; ++p) {
        const float* c = &rgb[static_cast<size_t>(p) * 3];
        grey.data[p] = static_cast<uint8_t>(
            std::lround(std::clamp(0.299f * c[0] + 0.587f * c[1] + 0.114f * c[2], 0.f, 1.f) * 255.f));
        if (gb.item[p] >= 0) {
          x0 = std::min(x0, p % opt.width);
          x1 = std::max(x1, p % opt.width);
          y0 = std::min(y0, p / opt.width);
          y1 = std::max(y1, p / opt.width);
        }
      }
      // SIFT on the object's box plus a margin only: the rest is flat background, and OpenCV's SIFT upsamples
      // the image 2x first, so the crop is most of the cost saving.
      constexpr int kMargin = 16;
      x0 = std::max(0, x0 - kMargin);
      y0 = std::max(0, y0 - kMargin);
      x1 = std::min(opt.width - 1, x1 + kMargin);
      y1 = std::min(opt.height - 1, y1 + kMargin);
      std::vector<cv::KeyPoint> kps;
      sift->detect(grey(cv::Rect(x0, y0, x1 - x0 + 1, y1 - y0 + 1)), kps);
      const Eigen::Isometry3d Tinv = T.inverse();
      for (const auto& kp : kps) {
        const int x = x0 + static_cast<int>(std::lround(kp.pt.x)),
                  y = y0 + static_cast<int>(std::lround(kp.pt.y));
        if (x < 0 || y < 0 || x >= opt.width || y >= opt.height) continue;
        const size_t p = static_cast<size_t>(y) * opt.width + x;
        if (gb.item[p] < 0) continue;  // detections on the silhouette's background side
        const double z = gb.depth[p];
        const Eigen::Vector3d pc((x - cam.cx) * z / cam.fx, (y - cam.cy) * z / cam.fy, z);
        pooled.push_back(Tinv * pc);
      }
    }
  if (views_used) *views_used = used;
  Points3 out(static_cast<Eigen::Index>(pooled.size()), 3);
  for (size_t i = 0; i < pooled.size(); ++i) out.row(static_cast<Eigen::Index>(i)) = pooled[i].transpose();
  return out;
}

KeypointResult compute_keypoints(const TexturedMesh& mesh, const KeypointOptions& opt) {
  KG_CHECK(opt.num_keypoints >= 1, "keypoints: expected num_keypoints >= 1");
  KG_CHECK(opt.n_polar >= 1 && opt.n_azimuth >= 1, "keypoints: expected at least one view");
  KeypointResult r;
  r.corners = bbox_corners(mesh);
  r.center = r.corners.colwise().mean().transpose();
  Points3 pool = sift_points_3d(mesh, opt, &r.views_used);
  r.detections = static_cast<int>(pool.rows());
  r.method = "sift-fps";
  if (pool.rows() < std::max(opt.min_detections, opt.num_keypoints)) {
    Generator g(opt.seed ^ 0x5f5u);
    pool = sample_surface_points(mesh, std::max(opt.surface_points, opt.num_keypoints), g);
    r.method = "surface-fps";
  }
  Generator g(opt.seed);
  const int first = static_cast<int>(g.randint(static_cast<uint64_t>(pool.rows())));
  const std::vector<int> idx = farthest_point_sampling(pool, opt.num_keypoints, first);
  r.keypoints.resize(opt.num_keypoints, 3);
  for (int i = 0; i < opt.num_keypoints; ++i) r.keypoints.row(i) = pool.row(idx[i]);
  return r;
}

void write_keypoint_files(const fs::path& dir, const std::string& name, const KeypointResult& r) {
  fs::create_directories(dir);
  write_xyz_file(dir / (name + "_" + std::to_string(r.keypoints.rows()) + "_kps.txt"), r.keypoints);
  write_xyz_file(dir / (name + "_corners.txt"), r.corners);
  Points3 c(1, 3);
  c.row(0) = r.center.transpose();
  write_xyz_file(dir / (name + "_center.txt"), c);
}

}  // namespace kg::data::synth

// Z-buffer rasteriser with near-plane clipping and perspective-correct barycentrics; deferred shading.
#include "data/synth/rasterizer.h"

#include <algorithm>
#include <cmath>

#include "core/check.h"

namespace kg::data::synth {
namespace {

struct ClipVertex {
  Eigen::Vector3f p;  // camera frame
  Eigen::Vector3f w;  // barycentric weights w.r.t. the original triangle
};

struct ScreenVertex {
  double x, y, invz;
  Eigen::Vector3f w;
};

// Sutherland-Hodgman against z >= near; a triangle gives at most 4 vertices.
int clip_near(const ClipVertex in[3], float near, ClipVertex out[4]) {
  int n = 0;
  for (int i = 0; i < 3; ++i) {
    const ClipVertex& a = in[i];
    const ClipVertex& b = in[(i + 1) % 3];
    const bool ina = a.p.z() >= near, inb = b.p.z() >= near;
    if (ina) out[n++] = a;
    if (ina != inb) {
      const float t = (near - a.p.z()) / (b.p.z() - a.p.z());
      out[n++] = {a.p + t * (b.p - a.p), a.w + t * (b.w - a.w)};
    }
  }
  return n;
}

void raster_triangle(const ScreenVertex& v0, const ScreenVertex& v1, const ScreenVertex& v2, int item,
                     int tri, GBuffer& gb) {
  const double area = (v1.x - v0.x) * (v2.y - v0.y) - (v1.y - v0.y) * (v2.x - v0.x);
  if (std::abs(area) < 1e-12) return;
  const double inv_area = 1.0 / area;
  const int x0 = std::max(0, static_cast<int>(std::ceil(std::min({v0.x, v1.x, v2.x}))));
  const int x1 = std::min(gb.width - 1, static_cast<int>(std::floor(std::max({v0.x, v1.x, v2.x}))));
  const int y0 = std::max(0, static_cast<int>(std::ceil(std::min({v0.y, v1.y, v2.y}))));
  const int y1 = std::min(gb.height - 1, static_cast<int>(std::floor(std::max({v0.y, v1.y, v2.y}))));
  if (x0 > x1 || y0 > y1) return;
  for (int y = y0; y <= y1; ++y) {
    const double py = y;
    for (int x = x0; x <= x1; ++x) {
      const double px = x;
      // Normalised edge functions = screen-space barycentrics (all >= 0 inside, for either winding).
      const double l0 = ((v1.x - px) * (v2.y - py) - (v1.y - py) * (v2.x - px)) * inv_area;
      const double l1 = ((v2.x - px) * (v0.y - py) - (v2.y - py) * (v0.x - px)) * inv_area;
      const double l2 = 1.0 - l0 - l1;
      if (l0 < 0 || l1 < 0 || l2 < 0) continue;
      const double invz = l0 * v0.invz + l1 * v1.invz + l2 * v2.invz;
      if (invz <= 0) continue;
      const float z = static_cast<float>(1.0 / invz);
      const size_t p = static_cast<size_t>(y) * gb.width + x;
      if (gb.item[p] >= 0 && z >= gb.depth[p]) continue;
      // Perspective-correct weights of the three screen vertices, then of the original triangle's vertices.
      const float q0 = static_cast<float>(l0 * v0.invz / invz), q1 = static_cast<float>(l1 * v1.invz / invz);
      const float q2 = 1.f - q0 - q1;
      const Eigen::Vector3f w = q0 * v0.w + q1 * v1.w + q2 * v2.w;
      gb.depth[p] = z;
      gb.item[p] = item;
      gb.tri[p] = tri;
      gb.b1[p] = w[1];
      gb.b2[p] = w[2];
    }
  }
}

}  // namespace

Eigen::Matrix3d PinholeCamera::K() const {
  Eigen::Matrix3d k;
  k << fx, 0, cx, 0, fy, cy, 0, 0, 1;
  return k;
}

PinholeCamera PinholeCamera::from_K(const Eigen::Matrix3d& K, int width, int height) {
  KG_CHECK(width > 0 && height > 0, "camera: expected a positive image size, got ", width, "x", height);
  KG_CHECK(K(0, 0) > 0 && K(1, 1) > 0, "camera: expected positive focal lengths");
  PinholeCamera c;
  c.fx = K(0, 0);
  c.fy = K(1, 1);
  c.cx = K(0, 2);
  c.cy = K(1, 2);
  c.width = width;
  c.height = height;
  return c;
}

void GBuffer::reset(int w, int h) {
  width = w;
  height = h;
  const size_t n = static_cast<size_t>(w) * h;
  depth.assign(n, 0.f);
  item.assign(n, -1);
  tri.assign(n, -1);
  b1.assign(n, 0.f);
  b2.assign(n, 0.f);
}

void rasterize(const PinholeCamera& cam, const std::vector<DrawItem>& items, GBuffer& gb, float near) {
  gb.reset(cam.width, cam.height);
  std::vector<Eigen::Vector3f> vc;
  for (size_t it = 0; it < items.size(); ++it) {
    const TexturedMesh& m = *items[it].mesh;
    vc.resize(m.positions.size());
    for (size_t i = 0; i < m.positions.size(); ++i) vc[i] = items[it].pose * m.positions[i];
    for (size_t t = 0; t < m.triangles.size(); ++t) {
      const Eigen::Vector3i& f = m.triangles[t];
      const ClipVertex in[3] = {{vc[f[0]], {1, 0, 0}}, {vc[f[1]], {0, 1, 0}}, {vc[f[2]], {0, 0, 1}}};
      if (in[0].p.z() < near && in[1].p.z() < near && in[2].p.z() < near) continue;
      ClipVertex poly[4];
      int n = 3;
      if (in[0].p.z() >= near && in[1].p.z() >= near && in[2].p.z() >= near)
        std::copy(in, in + 3, poly);
      else
        n = clip_near(in, near, poly);
      ScreenVertex sv[4];
      for (int k = 0; k < n; ++k) {
        const double z = poly[k].p.z();
        sv[k] = {cam.fx * poly[k].p.x() / z + cam.cx, cam.fy * poly[k].p.y() / z + cam.cy, 1.0 / z,
                 poly[k].w};
      }
      for (int k = 1; k + 1 < n; ++k)
        raster_triangle(sv[0], sv[k], sv[k + 1], static_cast<int>(it), static_cast<int>(t), gb);
    }
  }
}

Eigen::Vector3f gbuffer_normal(const std::vector<DrawItem>& items, const GBuffer& gb, int p) {
  const DrawItem& it = items[static_cast<size_t>(gb.item[p])];
  const Eigen::Vector3i& f = it.mesh->triangles[static_cast<size_t>(gb.tri[p])];
  const float w1 = gb.b1[p], w2 = gb.b2[p], w0 = 1.f - w1 - w2;
  const auto& N = it.mesh->normals;
  Eigen::Vector3f n = it.pose.linear() * (w0 * N[f[0]] + w1 * N[f[1]] + w2 * N[f[2]]);
  const float len = n.norm();
  n = len > 1e-12f ? Eigen::Vector3f(n / len) : Eigen::Vector3f(0, 0, -1);
  return n;
}

void shade(const PinholeCamera& cam, const std::vector<DrawItem>& items, const GBuffer& gb,
           const Lighting& light, const Eigen::Vector3f& background, std::vector<float>& rgb) {
  const int W = gb.width, H = gb.height;
  rgb.assign(static_cast<size_t>(W) * H * 3, 0.f);
  const Eigen::Vector3f L = light.to_light.normalized();
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const int p = y * W + x;
      float* out = &rgb[static_cast<size_t>(p) * 3];
      if (gb.item[p] < 0) {
        for (int k = 0; k < 3; ++k) out[k] = background[k];
        continue;
      }
      const DrawItem& it = items[static_cast<size_t>(gb.item[p])];
      const TexturedMesh& m = *it.mesh;
      const Eigen::Vector3i& f = m.triangles[static_cast<size_t>(gb.tri[p])];
      const float w1 = gb.b1[p], w2 = gb.b2[p], w0 = 1.f - w1 - w2;
      const Eigen::Vector2f uv = w0 * m.uvs[f[0]] + w1 * m.uvs[f[1]] + w2 * m.uvs[f[2]];
      const Eigen::Vector3f albedo = m.texture.sample(uv.x(), uv.y());
      const float z = gb.depth[p];
      const Eigen::Vector3f P(static_cast<float>((x - cam.cx) / cam.fx) * z,
                              static_cast<float>((y - cam.cy) / cam.fy) * z, z);
      const Eigen::Vector3f V = -P.normalized();
      Eigen::Vector3f n = gbuffer_normal(items, gb, p);
      if (n.dot(V) < 0) n = -n;
      const float diff = std::max(0.f, n.dot(L));
      const Eigen::Vector3f Hh = (L + V).normalized();
      const float spec = diff > 0 ? std::pow(std::max(0.f, n.dot(Hh)), light.shininess) : 0.f;
      const Eigen::Vector3f c = albedo.cwiseProduct(Eigen::Vector3f::Constant(light.ambient) +
                                                    light.diffuse * diff * light.colour) +
                                light.specular * spec * light.colour;
      for (int k = 0; k < 3; ++k) out[k] = std::clamp(c[k], 0.f, 1.f);
    }
}

}  // namespace kg::data::synth

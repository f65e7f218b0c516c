// Our own z-buffer rasteriser: pinhole camera, near-plane clipping, perspective-correct interpolation, then a
// deferred shading pass (Lambert + Blinn-Phong, one directional light). Single-threaded per image; callers
// render different frames on different threads. No anti-aliasing, no shadows.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "data/synth/mesh.h"

namespace kg::data::synth {

/// Pinhole camera: K (fx, fy, cx, cy in pixels), image width × height. Pixel (x, y) samples the ray through
/// the integer coordinate (x, y), the convention under which FFB6D back-projects depth: X = (x - cx) Z / fx.
struct PinholeCamera {
  double fx = 0, fy = 0, cx = 0, cy = 0;
  int width = 0, height = 0;
  Eigen::Matrix3d K() const;
  static PinholeCamera from_K(const Eigen::Matrix3d& K, int width, int height);
};

/// One mesh to draw: pose = object→camera (OpenCV axes: x right, y down, z forward), id ≥ 0 written to the
/// G-buffer (the caller's instance index).
struct DrawItem {
  const TexturedMesh* mesh = nullptr;
  Eigen::Isometry3f pose = Eigen::Isometry3f::Identity();
  int id = 0;
};

/// Per-pixel visibility: depth = camera z in metres (0 where nothing was drawn), item = DrawItem index (-1
/// empty), tri = triangle index, b1/b2 = perspective-correct barycentric weights of the triangle's vertices
/// 1 and 2 (vertex 0 gets 1 - b1 - b2). All arrays are (height, width) row-major.
struct GBuffer {
  int width = 0, height = 0;
  std::vector<float> depth;
  std::vector<int32_t> item;
  std::vector<int32_t> tri;
  std::vector<float> b1, b2;
  void reset(int w, int h);
};

/// Rasterises every item's triangles into `gb` (reset to the camera size first), nearest surface wins.
/// Triangles are clipped against the plane z = near (metres), so large support planes may pass behind the
/// camera. Both sides of every triangle are drawn (no back-face culling; meshes need not be closed).
void rasterize(const PinholeCamera& cam, const std::vector<DrawItem>& items, GBuffer& gb, float near = 0.02f);

/// One directional light plus ambient, in the camera frame.
struct Lighting {
  Eigen::Vector3f to_light = Eigen::Vector3f(0, 0, -1);  // unit vector from the surface towards the light
  Eigen::Vector3f colour = Eigen::Vector3f(1, 1, 1);
  float ambient = 0.35f;
  float diffuse = 0.75f;
  float specular = 0.15f;
  float shininess = 24.f;
};

/// Shades the G-buffer: albedo from the item's texture at the interpolated uv, normal from the interpolated
/// vertex normals (flipped to face the camera). rgb: (height, width, 3) floats in [0, 1]; pixels with no
/// surface get `background`.
void shade(const PinholeCamera& cam, const std::vector<DrawItem>& items, const GBuffer& gb,
           const Lighting& light, const Eigen::Vector3f& background, std::vector<float>& rgb);

/// Camera-frame unit normal (facing the camera) at pixel p of the G-buffer; p must be covered.
Eigen::Vector3f gbuffer_normal(const std::vector<DrawItem>& items, const GBuffer& gb, int p);

}  // namespace kg::data::synth

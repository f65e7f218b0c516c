// TexturedMesh (triangles + per-vertex normal/uv + one texture) and the primitive builders the procedural
// YCB objects are assembled from (lathe, box, convex prism, swept tube). No file I/O (see mesh_io.h).
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "data/synth/texture.h"

namespace kg::data::synth {

/// A triangle mesh with one texture. Positions in metres in the object frame; normals unit length;
/// uv in [0, 1]^2 indexing `texture` (v = 0 at the texture's bottom row).
struct TexturedMesh {
  std::vector<Eigen::Vector3f> positions;
  std::vector<Eigen::Vector3f> normals;
  std::vector<Eigen::Vector2f> uvs;
  std::vector<Eigen::Vector3i> triangles;  // vertex indices
  Texture texture;

  size_t num_vertices() const { return positions.size(); }
  size_t num_triangles() const { return triangles.size(); }
  /// Axis-aligned bounds of the positions. Throws kg::Error on an empty mesh.
  Eigen::AlignedBox3f bounds() const;
  /// Total surface area (m^2).
  float area() const;
  /// Checks sizes and index ranges and that every position is finite; throws kg::Error naming `what`.
  void validate(const std::string& what) const;
};

/// Geometry of one part before it gets its tile of the texture atlas: uv spans the part's own [0, 1]^2.
struct MeshPart {
  std::vector<Eigen::Vector3f> positions;
  std::vector<Eigen::Vector3f> normals;
  std::vector<Eigen::Vector2f> uvs;
  std::vector<Eigen::Vector3i> triangles;
  Painter painter;  // paints this part's tile

  /// Applies a rigid/affine transform (normals by the inverse transpose, renormalised).
  MeshPart& transform(const Eigen::Affine3f& T);
  MeshPart& translate(float x, float y, float z) {
    return transform(Eigen::Affine3f(Eigen::Translation3f(x, y, z)));
  }
  MeshPart& paint(Painter p) {
    painter = std::move(p);
    return *this;
  }
};

/// A 2-D profile point of a surface of revolution: radius r and height z (metres).
struct ProfilePoint {
  float r, z;
};

/// Surface of revolution about the z axis. Each strip is a smooth polyline of the profile, traversed so that
/// its outward normal is (dz, -dr) (e.g. bottom-to-top for an outer wall, top-to-bottom for an inner wall);
/// strips are not joined, which gives sharp edges between them. u = angle / 2π, v = arc length along all
/// strips (0 at the first point). `segments` around the axis.
MeshPart lathe(const std::vector<std::vector<ProfilePoint>>& strips, int segments);
/// Closed cylinder of radius r between heights z0 < z1 (side + two caps).
MeshPart cylinder(float r, float z0, float z1, int segments);
/// Axis-aligned box of size (sx, sy, sz) centred at the origin; faces laid out on a 3×2 grid of the tile.
MeshPart box(float sx, float sy, float sz);
/// Prism of a CONVEX polygon (counter-clockwise, in the xy plane) between z0 < z1.
MeshPart prism(const std::vector<Eigen::Vector2f>& polygon, float z0, float z1);
/// Rounded rectangle polygon (counter-clockwise) with corner radius rad, `per_corner` points per corner.
std::vector<Eigen::Vector2f> rounded_rect(float sx, float sy, float rad, int per_corner = 6);
/// Tube of circular cross-section swept along `path` (≥ 2 points) with per-point radius; closed with caps
/// when `caps`. `loop` joins the last point to the first (a torus-like ring; no caps then).
MeshPart tube(const std::vector<Eigen::Vector3f>& path, const std::vector<float>& radius, int segments,
              bool caps, bool loop = false);
/// Sphere-like ellipsoid with semi-axes (rx, ry, rz) centred at the origin.
MeshPart ellipsoid(float rx, float ry, float rz, int segments);

/// Joins parts into one mesh: the texture atlas (atlas_size² texels) gets a grid of tiles, one per part,
/// painted by the part's painter, and each part's uv is mapped into its tile (inset by 2 texels so bilinear
/// sampling never bleeds into a neighbour). When `centre` the result is translated so that its bounding-box
/// centre is the origin (YCB models are centred roughly so; FFB6D's object "centre" is the box centre).
TexturedMesh assemble(const std::vector<MeshPart>& parts, int atlas_size, bool centre = true);

/// Applies T to positions and normals of a finished mesh.
void transform_mesh(TexturedMesh& mesh, const Eigen::Affine3f& T);

}  // namespace kg::data::synth

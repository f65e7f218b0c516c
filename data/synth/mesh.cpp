// Primitive builders (lathe, box, prism, tube, ellipsoid) and the atlas assembly of parts into a
// TexturedMesh.
#include "data/synth/mesh.h"

#include <algorithm>
#include <cmath>

#include "core/check.h"

namespace kg::data::synth {
namespace {

constexpr float kTwoPi = 6.28318530718f;

void append_quad_grid(MeshPart& m, int first, int rows, int cols) {
  // Vertices laid out row-major (rows × (cols + 1)); quads between consecutive rows.
  const int stride = cols + 1;
  for (int i = 0; i + 1 < rows; ++i)
    for (int j = 0; j < cols; ++j) {
      const int a = first + i * stride + j, b = a + 1, c = a + stride, d = c + 1;
      m.triangles.emplace_back(a, b, d);
      m.triangles.emplace_back(a, d, c);
    }
}

Eigen::Vector3f any_perpendicular(const Eigen::Vector3f& t) {
  const Eigen::Vector3f a = std::abs(t.x()) < 0.9f ? Eigen::Vector3f::UnitX() : Eigen::Vector3f::UnitY();
  return (a - a.dot(t) * t).normalized();
}

}  // namespace

Eigen::AlignedBox3f TexturedMesh::bounds() const {
  KG_CHECK(!positions.empty(), "TexturedMesh::bounds: empty mesh");
  Eigen::AlignedBox3f b;
  for (const auto& p : positions) b.extend(p);
  return b;
}

float TexturedMesh::area() const {
  double a = 0;
  for (const auto& t : triangles)
    a += 0.5 * (positions[t[1]] - positions[t[0]]).cross(positions[t[2]] - positions[t[0]]).norm();
  return static_cast<float>(a);
}

void TexturedMesh::validate(const std::string& what) const {
  KG_CHECK(!positions.empty() && !triangles.empty(), what, ": mesh has no vertices or no triangles");
  KG_CHECK(normals.size() == positions.size() && uvs.size() == positions.size(), what,
           ": expected one normal and one uv per vertex, got ", positions.size(), " vertices, ",
           normals.size(), " normals, ", uvs.size(), " uvs");
  const int n = static_cast<int>(positions.size());
  for (const auto& t : triangles)
    for (int k = 0; k < 3; ++k)
      KG_CHECK(t[k] >= 0 && t[k] < n, what, ": triangle index ", t[k], " out of range [0, ", n, ")");
  for (const auto& p : positions) KG_CHECK(p.allFinite(), what, ": vertex position is not finite");
  KG_CHECK(!texture.empty(), what, ": mesh has no texture");
}

MeshPart& MeshPart::transform(const Eigen::Affine3f& T) {
  const Eigen::Matrix3f nm = T.linear().inverse().transpose();
  for (auto& p : positions) p = T * p;
  for (auto& n : normals) n = (nm * n).normalized();
  return *this;
}

MeshPart lathe(const std::vector<std::vector<ProfilePoint>>& strips, int segments) {
  KG_CHECK(segments >= 3, "lathe: expected at least 3 segments");
  MeshPart m;
  float total = 0;
  for (const auto& s : strips)
    for (size_t i = 1; i < s.size(); ++i) total += std::hypot(s[i].r - s[i - 1].r, s[i].z - s[i - 1].z);
  KG_CHECK(total > 0, "lathe: degenerate profile");
  float arc = 0;
  for (const auto& s : strips) {
    KG_CHECK(s.size() >= 2, "lathe: a strip needs at least 2 points");
    const int first = static_cast<int>(m.positions.size());
    for (size_t i = 0; i < s.size(); ++i) {
      if (i > 0) arc += std::hypot(s[i].r - s[i - 1].r, s[i].z - s[i - 1].z);
      const ProfilePoint& a = s[i == 0 ? 0 : i - 1];
      const ProfilePoint& b = s[i + 1 < s.size() ? i + 1 : i];
      Eigen::Vector2f n2(b.z - a.z, -(b.r - a.r));
      n2.normalize();
      for (int j = 0; j <= segments; ++j) {
        const float th = kTwoPi * static_cast<float>(j) / static_cast<float>(segments);
        const float c = std::cos(th), sn = std::sin(th);
        m.positions.emplace_back(s[i].r * c, s[i].r * sn, s[i].z);
        m.normals.emplace_back(n2.x() * c, n2.x() * sn, n2.y());
        m.uvs.emplace_back(static_cast<float>(j) / static_cast<float>(segments), arc / total);
      }
    }
    append_quad_grid(m, first, static_cast<int>(s.size()), segments);
  }
  return m;
}

MeshPart cylinder(float r, float z0, float z1, int segments) {
  return lathe({{{0, z0}, {r, z0}}, {{r, z0}, {r, z1}}, {{r, z1}, {0, z1}}}, segments);
}

MeshPart box(float sx, float sy, float sz) {
  MeshPart m;
  const Eigen::Vector3f h(sx / 2, sy / 2, sz / 2);
  // (normal axis, sign): +x, -x, +y, -y, +z, -z; e1 × e2 = n.
  for (int f = 0; f < 6; ++f) {
    const int axis = f / 2;
    const float sign = (f % 2 == 0) ? 1.f : -1.f;
    Eigen::Vector3f n = Eigen::Vector3f::Zero();
    n[axis] = sign;
    Eigen::Vector3f e1 = Eigen::Vector3f::Zero(), e2 = Eigen::Vector3f::Zero();
    e1[(axis + 1) % 3] = 1.f;
    e2[(axis + 2) % 3] = 1.f;
    if (sign < 0) e1 = -e1;
    const float h1 = h[(axis + 1) % 3], h2 = h[(axis + 2) % 3];
    const Eigen::Vector3f c = n.cwiseProduct(h);
    const float col = static_cast<float>(f % 3), row = static_cast<float>(f / 3);
    const int first = static_cast<int>(m.positions.size());
    for (int t = 0; t <= 1; ++t)
      for (int s = 0; s <= 1; ++s) {
        m.positions.push_back(c + e1 * h1 * (2.f * s - 1.f) + e2 * h2 * (2.f * t - 1.f));
        m.normals.push_back(n);
        m.uvs.emplace_back((col + static_cast<float>(s)) / 3.f, (row + static_cast<float>(t)) / 2.f);
      }
    append_quad_grid(m, first, 2, 1);
  }
  return m;
}

MeshPart prism(const std::vector<Eigen::Vector2f>& poly, float z0, float z1) {
  KG_CHECK(poly.size() >= 3, "prism: polygon needs at least 3 points");
  MeshPart m;
  const int n = static_cast<int>(poly.size());
  float perim = 0;
  for (int i = 0; i < n; ++i) perim += (poly[(i + 1) % n] - poly[i]).norm();
  Eigen::AlignedBox2f bb;
  for (const auto& p : poly) bb.extend(p);
  const Eigen::Vector2f ext = bb.sizes().cwiseMax(1e-9f);
  // Sides: flat quads, uv u = perimeter fraction, v in [0, 0.5].
  float run = 0;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2f a = poly[i], b = poly[(i + 1) % n];
    const float len = (b - a).norm();
    const Eigen::Vector2f d = (b - a) / std::max(len, 1e-12f);
    const Eigen::Vector3f nn(d.y(), -d.x(), 0.f);  // outward for a counter-clockwise polygon
    const int first = static_cast<int>(m.positions.size());
    const float u0 = run / perim, u1 = (run + len) / perim;
    for (int t = 0; t <= 1; ++t)
      for (int s = 0; s <= 1; ++s) {
        const Eigen::Vector2f p = s ? b : a;
        m.positions.emplace_back(p.x(), p.y(), t ? z1 : z0);
        m.normals.push_back(nn);
        m.uvs.emplace_back(s ? u1 : u0, t ? 0.5f : 0.f);
      }
    append_quad_grid(m, first, 2, 1);
    run += len;
  }
  // Caps: fans; top in u [0, 0.5], bottom in u [0.5, 1], v [0.5, 1].
  for (int cap = 0; cap < 2; ++cap) {
    const float z = cap == 0 ? z1 : z0;
    const Eigen::Vector3f nn(0, 0, cap == 0 ? 1.f : -1.f);
    const int first = static_cast<int>(m.positions.size());
    for (const auto& p : poly) {
      m.positions.emplace_back(p.x(), p.y(), z);
      m.normals.push_back(nn);
      const Eigen::Vector2f q = (p - bb.min()).cwiseQuotient(ext);
      m.uvs.emplace_back(0.5f * static_cast<float>(cap) + 0.5f * q.x(), 0.5f + 0.5f * q.y());
    }
    for (int i = 1; i + 1 < n; ++i) {
      if (cap == 0)
        m.triangles.emplace_back(first, first + i, first + i + 1);
      else
        m.triangles.emplace_back(first, first + i + 1, first + i);
    }
  }
  return m;
}

std::vector<Eigen::Vector2f> rounded_rect(float sx, float sy, float rad, int per_corner) {
  rad = std::min({rad, sx / 2, sy / 2});
  const float cx = sx / 2 - rad, cy = sy / 2 - rad;
  const Eigen::Vector2f centres[4] = {{cx, -cy}, {cx, cy}, {-cx, cy}, {-cx, -cy}};
  std::vector<Eigen::Vector2f> out;
  for (int c = 0; c < 4; ++c)
    for (int k = 0; k <= per_corner; ++k) {
      const float th = kTwoPi * (static_cast<float>(c) * 0.25f - 0.25f +
                                 0.25f * static_cast<float>(k) / static_cast<float>(per_corner));
      out.push_back(centres[c] + rad * Eigen::Vector2f(std::cos(th), std::sin(th)));
    }
  return out;
}

MeshPart tube(const std::vector<Eigen::Vector3f>& path, const std::vector<float>& radius, int segments,
              bool caps, bool loop) {
  KG_CHECK(path.size() >= 2 && radius.size() == path.size(),
           "tube: expected >= 2 path points and one radius each");
  MeshPart m;
  const int n = static_cast<int>(path.size());
  const int rows = loop ? n + 1 : n;
  std::vector<Eigen::Vector3f> T(rows), N(rows);
  auto pt = [&](int i) { return path[((i % n) + n) % n]; };
  for (int i = 0; i < rows; ++i) {
    Eigen::Vector3f d =
        loop ? (pt(i + 1) - pt(i - 1)) : (pt(std::min(i + 1, n - 1)) - pt(std::max(i - 1, 0)));
    T[i] = d.normalized();
  }
  N[0] = any_perpendicular(T[0]);
  for (int i = 1; i < rows; ++i) {
    Eigen::Vector3f v = N[i - 1] - N[i - 1].dot(T[i]) * T[i];
    N[i] = v.norm() > 1e-6f ? v.normalized() : any_perpendicular(T[i]);
  }
  const int first = 0;
  for (int i = 0; i < rows; ++i) {
    const Eigen::Vector3f B = T[i].cross(N[i]);
    const float r = radius[static_cast<size_t>(i % n)];
    for (int j = 0; j <= segments; ++j) {
      const float th = kTwoPi * static_cast<float>(j) / static_cast<float>(segments);
      const Eigen::Vector3f dir = std::cos(th) * N[i] + std::sin(th) * B;
      m.positions.push_back(pt(i) + r * dir);
      m.normals.push_back(dir);
      m.uvs.emplace_back(static_cast<float>(j) / static_cast<float>(segments),
                         static_cast<float>(i) / static_cast<float>(rows - 1));
    }
  }
  append_quad_grid(m, first, rows, segments);
  if (caps && !loop) {
    for (int end = 0; end < 2; ++end) {
      const int i = end == 0 ? 0 : n - 1;
      const Eigen::Vector3f nn = end == 0 ? Eigen::Vector3f(-T[i]) : Eigen::Vector3f(T[i]);
      const Eigen::Vector3f B = T[i].cross(N[i]);
      const int c = static_cast<int>(m.positions.size());
      m.positions.push_back(path[i]);
      m.normals.push_back(nn);
      m.uvs.emplace_back(0.5f, end == 0 ? 0.f : 1.f);
      for (int j = 0; j < segments; ++j) {
        const float th = kTwoPi * static_cast<float>(j) / static_cast<float>(segments);
        m.positions.push_back(path[i] + radius[i] * (std::cos(th) * N[i] + std::sin(th) * B));
        m.normals.push_back(nn);
        m.uvs.emplace_back(0.5f, end == 0 ? 0.f : 1.f);
      }
      for (int j = 0; j < segments; ++j) m.triangles.emplace_back(c, c + 1 + j, c + 1 + (j + 1) % segments);
    }
  }
  return m;
}

MeshPart ellipsoid(float rx, float ry, float rz, int segments) {
  std::vector<ProfilePoint> prof;
  const int rings = std::max(4, segments / 2);
  for (int i = 0; i <= rings; ++i) {
    const float phi = 0.5f * kTwoPi * static_cast<float>(i) / static_cast<float>(rings);
    prof.push_back({std::sin(phi), -std::cos(phi)});
  }
  MeshPart m = lathe({prof}, segments);
  Eigen::Affine3f S = Eigen::Affine3f::Identity();
  S.linear() = Eigen::Vector3f(rx, ry, rz).asDiagonal();
  m.transform(S);
  return m;
}

TexturedMesh assemble(const std::vector<MeshPart>& parts, int atlas_size, bool centre) {
  KG_CHECK(!parts.empty(), "assemble: no parts");
  const int g = static_cast<int>(std::ceil(std::sqrt(static_cast<double>(parts.size()))));
  const int ts = atlas_size / g;
  KG_CHECK(ts > 8, "assemble: atlas too small for ", parts.size(), " parts");
  constexpr int kInset = 2;
  TexturedMesh out;
  out.texture = Texture(atlas_size, atlas_size);
  const float inner = static_cast<float>(ts - 2 * kInset);
  for (size_t k = 0; k < parts.size(); ++k) {
    const MeshPart& p = parts[k];
    const int col = static_cast<int>(k) % g, row = static_cast<int>(k) / g;
    const int x0 = col * ts, y0 = row * ts;  // top-left texel of the tile
    const Painter painter = p.painter ? p.painter : solid(Rgb(0.5f, 0.5f, 0.5f));
    for (int y = 0; y < ts; ++y)
      for (int x = 0; x < ts; ++x) {
        const float u = std::clamp((static_cast<float>(x - kInset) + 0.5f) / inner, 0.f, 1.f);
        const float v = std::clamp(1.f - (static_cast<float>(y - kInset) + 0.5f) / inner, 0.f, 1.f);
        out.texture.set(x0 + x, y0 + y, painter(u, v));
      }
    const int base = static_cast<int>(out.positions.size());
    const float A = static_cast<float>(atlas_size);
    for (size_t i = 0; i < p.positions.size(); ++i) {
      out.positions.push_back(p.positions[i]);
      out.normals.push_back(p.normals[i]);
      const float u = (static_cast<float>(x0 + kInset) + p.uvs[i].x() * inner) / A;
      const float v = 1.f - (static_cast<float>(y0 + kInset) + (1.f - p.uvs[i].y()) * inner) / A;
      out.uvs.emplace_back(u, v);
    }
    for (const auto& t : p.triangles) out.triangles.emplace_back(t[0] + base, t[1] + base, t[2] + base);
  }
  if (centre) {
    const Eigen::Vector3f c = out.bounds().center();
    for (auto& q : out.positions) q -= c;
  }
  return out;
}

void transform_mesh(TexturedMesh& mesh, const Eigen::Affine3f& T) {
  const Eigen::Matrix3f nm = T.linear().inverse().transpose();
  for (auto& p : mesh.positions) p = T * p;
  for (auto& n : mesh.normals) n = (nm * n).normalized();
}

}  // namespace kg::data::synth

// User mesh loading (assimp through data/object_models.h), OBJ/MTL/texture writing, surface sampling.
#include "data/synth/mesh_io.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "core/atomic_file.h"
#include "core/check.h"
#include "data/image_io.h"

namespace kg::data::synth {

namespace fs = std::filesystem;

TexturedMesh load_user_mesh(const fs::path& path, double scale, uint32_t texture_seed) {
  KG_CHECK(std::isfinite(scale) && scale > 0, "mesh ", path, ": expected a positive scale, got ", scale);
  const TriMesh tm = read_mesh(path);
  TexturedMesh m;
  const auto nv = tm.vertices.rows();
  for (Eigen::Index i = 0; i < nv; ++i) {
    const Eigen::Vector3d p = tm.vertices.row(i).transpose() * scale;
    KG_CHECK(p.allFinite(), "mesh ", path, ": vertex ", i, " is not finite");
    m.positions.push_back(p.cast<float>());
  }
  for (Eigen::Index f = 0; f < tm.faces.rows(); ++f) {
    const Eigen::Vector3i t = tm.faces.row(f).transpose();
    KG_CHECK(t.minCoeff() >= 0 && t.maxCoeff() < nv, "mesh ", path, ": face ", f,
             " indexes a missing vertex");
    m.triangles.push_back(t);
  }
  const Eigen::AlignedBox3f bb = m.bounds();
  const double diam = bb.diagonal().norm();
  KG_CHECK(diam >= 0.005 && diam <= 2.0, "mesh ", path, ": bounding-box diagonal is ", diam,
           " m after scale ", scale,
           "; expected 0.005..2 m (for a file in millimetres use --mesh-scale 0.001)");
  // Area-weighted vertex normals.
  m.normals.assign(m.positions.size(), Eigen::Vector3f::Zero());
  for (const auto& t : m.triangles) {
    const Eigen::Vector3f n =
        (m.positions[t[1]] - m.positions[t[0]]).cross(m.positions[t[2]] - m.positions[t[0]]);
    for (int k = 0; k < 3; ++k) m.normals[t[k]] += n;
  }
  for (auto& n : m.normals) n = n.norm() > 0 ? Eigen::Vector3f(n.normalized()) : Eigen::Vector3f::UnitZ();
  if (tm.uv.rows() == nv && !tm.texture.empty()) {
    for (Eigen::Index i = 0; i < nv; ++i)
      m.uvs.emplace_back(static_cast<float>(tm.uv(i, 0)), static_cast<float>(tm.uv(i, 1)));
    const cv::Mat img = read_color_png(tm.texture);
    m.texture = Texture(img.cols, img.rows);
    for (int y = 0; y < img.rows; ++y)
      std::copy(img.ptr<uint8_t>(y), img.ptr<uint8_t>(y) + 3 * img.cols,
                &m.texture.rgb[static_cast<size_t>(y) * img.cols * 3]);
    m.texture.repeat = true;  // user uvs may leave [0, 1]
  } else {
    // Spherical uvs about the box centre and a procedural texture: the seam is harmless for SIFT and
    // training.
    const Eigen::Vector3f c = bb.center();
    for (const auto& p : m.positions) {
      const Eigen::Vector3f d = (p - c).normalized();
      const float u = 0.5f + std::atan2(d.y(), d.x()) / 6.2831853f;
      const float v = 0.5f + std::asin(std::clamp(d.z(), -1.f, 1.f)) / 3.14159265f;
      m.uvs.emplace_back(u, v);
    }
    m.texture = Texture(512, 512);
    const float h = static_cast<float>(texture_seed % 97) / 97.f;
    paint_rect(
        m.texture, 0, 0, 512, 512,
        with_logo(label_pattern(hsv(h, 0.6f, 0.8f), hsv(h + 0.5f, 0.7f, 0.6f), 0.3f, 0.5f, texture_seed),
                  hsv(h + 0.25f, 0.8f, 0.9f), 0.7f, 0.7f, 0.08f));
  }
  m.validate("mesh " + path.string());
  return m;
}

void write_textured_obj(const fs::path& dir, const TexturedMesh& mesh) {
  mesh.validate("write_textured_obj " + dir.string());
  fs::create_directories(dir);
  std::string obj = "# kgpose synthetic model (metres)\nmtllib textured.mtl\n";
  obj.reserve(mesh.num_vertices() * 100 + mesh.num_triangles() * 40);
  char buf[160];
  for (const auto& p : mesh.positions) {
    std::snprintf(buf, sizeof buf, "v %.7g %.7g %.7g\n", p.x(), p.y(), p.z());
    obj += buf;
  }
  for (const auto& t : mesh.uvs) {
    std::snprintf(buf, sizeof buf, "vt %.7g %.7g\n", t.x(), t.y());
    obj += buf;
  }
  for (const auto& n : mesh.normals) {
    std::snprintf(buf, sizeof buf, "vn %.6g %.6g %.6g\n", n.x(), n.y(), n.z());
    obj += buf;
  }
  obj += "usemtl material_0\n";
  for (const auto& f : mesh.triangles) {
    const int a = f[0] + 1, b = f[1] + 1, c = f[2] + 1;
    std::snprintf(buf, sizeof buf, "f %d/%d/%d %d/%d/%d %d/%d/%d\n", a, a, a, b, b, b, c, c, c);
    obj += buf;
  }
  write_text_atomically(dir / "textured.obj", obj);
  write_text_atomically(
      dir / "textured.mtl",
      "newmtl material_0\nKa 0.2 0.2 0.2\nKd 0.8 0.8 0.8\nKs 0 0 0\nmap_Kd texture_map.png\n");
  cv::Mat img(mesh.texture.height, mesh.texture.width, CV_8UC3,
              const_cast<uint8_t*>(mesh.texture.rgb.data()));
  write_color_png(dir / "texture_map.png", img);
}

void write_bop_ply(const fs::path& ply, const fs::path& texture, const TexturedMesh& mesh) {
  mesh.validate("write_bop_ply " + ply.string());
  const bool uv = mesh.uvs.size() == mesh.num_vertices();
  std::string text = "ply\nformat ascii 1.0\ncomment kgpose synthetic model (millimetres)\n";
  if (uv) text += "comment TextureFile " + texture.filename().string() + "\n";
  text += "element vertex " + std::to_string(mesh.num_vertices()) +
          "\nproperty float x\nproperty float y\nproperty float z\n"
          "property float nx\nproperty float ny\nproperty float nz\n";
  if (uv) text += "property float texture_u\nproperty float texture_v\n";
  text += "element face " + std::to_string(mesh.num_triangles()) +
          "\nproperty list uchar int vertex_indices\nend_header\n";
  text.reserve(text.size() + mesh.num_vertices() * 90 + mesh.num_triangles() * 24);
  char buf[200];
  for (size_t i = 0; i < mesh.num_vertices(); ++i) {
    const Eigen::Vector3f p = mesh.positions[i] * 1000.f;
    const Eigen::Vector3f n = i < mesh.normals.size() ? mesh.normals[i] : Eigen::Vector3f::Zero();
    int len = std::snprintf(buf, sizeof buf, "%.7g %.7g %.7g %.6g %.6g %.6g", p.x(), p.y(), p.z(), n.x(),
                            n.y(), n.z());
    if (uv) len += std::snprintf(buf + len, sizeof buf - len, " %.7g %.7g", mesh.uvs[i].x(), mesh.uvs[i].y());
    text.append(buf, static_cast<size_t>(len));
    text += '\n';
  }
  for (const auto& f : mesh.triangles) {
    std::snprintf(buf, sizeof buf, "3 %d %d %d\n", f[0], f[1], f[2]);
    text += buf;
  }
  write_text_atomically(ply, text);
  if (uv && !mesh.texture.empty()) {
    cv::Mat img(mesh.texture.height, mesh.texture.width, CV_8UC3,
                const_cast<uint8_t*>(mesh.texture.rgb.data()));
    write_color_png(texture, img);
  }
}

Points3 sample_surface_points(const TexturedMesh& mesh, int n, Generator& gen) {
  return sample_triangle_surface(mesh.positions, mesh.triangles, n, gen);
}

namespace {
// Closest point on triangle (a, b, c) to p (Ericson, Real-Time Collision Detection §5.1.5, region tests).
Eigen::Vector3d closest_on_triangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                                    const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return a;
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return b;
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return a + d1 / (d1 - d3) * ab;
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return c;
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return a + d2 / (d2 - d6) * ac;
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) return b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b);
  const double denom = 1.0 / (va + vb + vc);
  return a + ab * (vb * denom) + ac * (vc * denom);
}
}  // namespace

double distance_to_surface(const TexturedMesh& mesh, const Eigen::Vector3d& p) {
  double best = 1e30;
  for (const auto& t : mesh.triangles) {
    const Eigen::Vector3d q =
        closest_on_triangle(p, mesh.positions[t[0]].cast<double>(), mesh.positions[t[1]].cast<double>(),
                            mesh.positions[t[2]].cast<double>());
    best = std::min(best, (q - p).squaredNorm());
  }
  return std::sqrt(best);
}

}  // namespace kg::data::synth

// Object model files: xyz point lists, keypoints, corners (plain text) and meshes (assimp).
#include "data/object_models.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include <assimp/postprocess.h>
#include <assimp/scene.h>
#include <Eigen/Geometry>
#include <assimp/Importer.hpp>

#include "core/check.h"
#include "core/random.h"
#include "data/atomic_file.h"
#include "data/bop_format.h"
#include "data/ycb_classes.h"

namespace kg::data {

namespace fs = std::filesystem;

Points3 read_xyz_file(const fs::path& path, int expect_rows) {
  KG_CHECK(fs::exists(path), "missing point file ", path);
  const std::string text = read_text_file(path);
  std::vector<double> v;
  std::istringstream lines(text);
  std::string line;
  int lineno = 0;
  while (std::getline(lines, line)) {
    ++lineno;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::istringstream ls(line);
    double x, y, z;
    const std::string shown =
        line.size() <= 80 ? line
                          : line.substr(0, 60) + "... (" + std::to_string(line.size()) + " characters)";
    KG_CHECK(static_cast<bool>(ls >> x >> y >> z), path.string(), ":", lineno,
             ": expected 3 numbers \"x y z\", got \"", shown, "\"");
    KG_CHECK(std::isfinite(x) && std::isfinite(y) && std::isfinite(z), path.string(), ":", lineno,
             ": non-finite coordinate");
    KG_CHECK(std::abs(x) <= kMaxModelCoordinate && std::abs(y) <= kMaxModelCoordinate &&
                 std::abs(z) <= kMaxModelCoordinate,
             path.string(), ":", lineno, ": coordinate beyond ", kMaxModelCoordinate, " m in \"", shown,
             "\" (expected metres in the object frame)");
    v.insert(v.end(), {x, y, z});
  }
  const auto rows = static_cast<Eigen::Index>(v.size() / 3);
  KG_CHECK(rows > 0, path, ": holds no point");
  KG_CHECK(expect_rows <= 0 || rows == expect_rows, path, ": holds ", rows, " points, expected ",
           expect_rows);
  Points3 pts(rows, 3);
  for (Eigen::Index i = 0; i < rows; ++i)
    for (int c = 0; c < 3; ++c) pts(i, c) = v[static_cast<size_t>(3 * i + c)];
  return pts;
}

void check_model_extent(const Points3& points, const std::string& file) {
  if (points.rows() == 0) return;
  const double extent = (points.colwise().maxCoeff() - points.colwise().minCoeff()).norm();
  KG_CHECK(extent <= kMaxModelExtent, "object model ", file, " spans ", extent,
           " (bounding-box diagonal), more than ", kMaxModelExtent,
           " m: the points must be in metres (in millimetres or centimetres?)");
}

void write_xyz_file(const fs::path& path, const Points3& pts) {
  std::string out;
  out.reserve(static_cast<size_t>(pts.rows()) * 30);
  char buf[96];
  for (Eigen::Index i = 0; i < pts.rows(); ++i) {
    std::snprintf(buf, sizeof buf, "%.9g %.9g %.9g\n", pts(i, 0), pts(i, 1), pts(i, 2));
    out += buf;
  }
  write_text_atomically(path, out);
}

TriMesh read_mesh(const fs::path& path) {
  KG_CHECK(fs::exists(path), "missing mesh file ", path);
  Assimp::Importer imp;
  // No JoinIdenticalVertices: it would reorder vertices; OBJ vertices keep their file order per mesh.
  const aiScene* scene = imp.ReadFile(path.string(), aiProcess_Triangulate);
  KG_CHECK(scene != nullptr && scene->mRootNode != nullptr, "cannot read mesh ", path, ": ",
           imp.GetErrorString());
  size_t nv = 0, nf = 0;
  bool all_uv = scene->mNumMeshes > 0;
  for (unsigned m = 0; m < scene->mNumMeshes; ++m) {
    nv += scene->mMeshes[m]->mNumVertices;
    for (unsigned f = 0; f < scene->mMeshes[m]->mNumFaces; ++f)
      nf += scene->mMeshes[m]->mFaces[f].mNumIndices == 3;
    all_uv = all_uv && scene->mMeshes[m]->HasTextureCoords(0);
  }
  KG_CHECK(nf > 0, "mesh ", path, " has no triangle");
  TriMesh mesh;
  mesh.vertices.resize(static_cast<Eigen::Index>(nv), 3);
  mesh.faces.resize(static_cast<Eigen::Index>(nf), 3);
  if (all_uv) mesh.uv.resize(static_cast<Eigen::Index>(nv), 2);
  Eigen::Index vi = 0, fi = 0;
  for (unsigned m = 0; m < scene->mNumMeshes; ++m) {
    const aiMesh* am = scene->mMeshes[m];
    const Eigen::Index base = vi;
    for (unsigned v = 0; v < am->mNumVertices; ++v, ++vi) {
      mesh.vertices.row(vi) << am->mVertices[v].x, am->mVertices[v].y, am->mVertices[v].z;
      if (all_uv) mesh.uv.row(vi) << am->mTextureCoords[0][v].x, am->mTextureCoords[0][v].y;
    }
    for (unsigned f = 0; f < am->mNumFaces; ++f) {
      const aiFace& face = am->mFaces[f];
      if (face.mNumIndices != 3) continue;  // points/lines left by Triangulate
      mesh.faces.row(fi++) << static_cast<int>(base + face.mIndices[0]),
          static_cast<int>(base + face.mIndices[1]), static_cast<int>(base + face.mIndices[2]);
    }
  }
  for (unsigned m = 0; m < scene->mNumMaterials && mesh.texture.empty(); ++m) {
    aiString tex;
    if (scene->mMaterials[m]->GetTexture(aiTextureType_DIFFUSE, 0, &tex) == AI_SUCCESS && tex.length > 0)
      mesh.texture = fs::absolute(path.parent_path() / tex.C_Str());
  }
  return mesh;
}

bool ModelPaths::bop() const {
  return std::any_of(bop_obj_ids.begin(), bop_obj_ids.end(), [](int o) { return o != 0; });
}

fs::path ModelPaths::points(int cls) const {
  if (bop()) {
    KG_CHECK(cls >= 1 && cls <= kNumYcbObjects && bop_obj_ids[static_cast<size_t>(cls - 1)] > 0,
             "BOP dataset ", root, ": class ", cls, " has no obj_id in the object table (data.bop_obj_ids)");
    return root / "models" / ("obj_" + bop_id(bop_obj_ids[static_cast<size_t>(cls - 1)]) + ".ply");
  }
  return root / "models" / std::string(ycb_class_name(cls)) / "points.xyz";
}

Points3 sample_triangle_surface(const std::vector<Eigen::Vector3f>& positions,
                                const std::vector<Eigen::Vector3i>& triangles, int n, Generator& gen) {
  KG_CHECK(n > 0 && !triangles.empty(), "sample_triangle_surface: expected n > 0 and a non-empty mesh");
  std::vector<double> cdf;
  cdf.reserve(triangles.size());
  double acc = 0;
  for (const auto& t : triangles) {
    acc += 0.5 *
           (positions[t[1]] - positions[t[0]]).cross(positions[t[2]] - positions[t[0]]).cast<double>().norm();
    cdf.push_back(acc);
  }
  KG_CHECK(acc > 0, "sample_triangle_surface: mesh has zero area");
  Points3 out(n, 3);
  for (int i = 0; i < n; ++i) {
    const double r = gen.uniform() * acc;
    const size_t k = std::min(cdf.size() - 1,
                              static_cast<size_t>(std::upper_bound(cdf.begin(), cdf.end(), r) - cdf.begin()));
    const auto& t = triangles[k];
    double a = gen.uniform(), b = gen.uniform();
    if (a + b > 1) {
      a = 1 - a;
      b = 1 - b;
    }
    const Eigen::Vector3d p0 = positions[t[0]].cast<double>(), p1 = positions[t[1]].cast<double>(),
                          p2 = positions[t[2]].cast<double>();
    out.row(i) = (p0 + a * (p1 - p0) + b * (p2 - p0)).transpose();
  }
  return out;
}

Points3 read_model_points(const ModelPaths& paths, int cls) {
  const fs::path file = paths.points(cls);
  if (!paths.bop()) return read_xyz_file(file);
  const TriMesh mesh = read_mesh(file);
  KG_CHECK(mesh.vertices.allFinite(), "BOP model ", file, " has a vertex that is not a finite number");
  std::vector<Eigen::Vector3f> positions(static_cast<size_t>(mesh.vertices.rows()));
  for (size_t i = 0; i < positions.size(); ++i)
    positions[i] = (mesh.vertices.row(static_cast<Eigen::Index>(i)).transpose() / 1000.0).cast<float>();
  std::vector<Eigen::Vector3i> triangles(static_cast<size_t>(mesh.faces.rows()));
  for (size_t i = 0; i < triangles.size(); ++i)
    triangles[i] = mesh.faces.row(static_cast<Eigen::Index>(i)).transpose();
  Generator gen = Generator::derive(kBopModelPointSeed, {static_cast<uint64_t>(cls)});
  try {
    return sample_triangle_surface(positions, triangles, kBopModelPoints, gen);
  } catch (const Error& e) {
    KG_FAIL("BOP model ", file, ": ", e.what());
  }
}
fs::path ModelPaths::mesh(int cls) const {
  return root / "models" / std::string(ycb_class_name(cls)) / "textured.obj";
}
fs::path ModelPaths::keypoints(int cls) const {
  const fs::path dir = keypoint_dir.empty() ? root / "keypoints" : keypoint_dir;
  return dir / (std::string(ycb_class_name(cls)) + "_8_kps.txt");
}
fs::path ModelPaths::corners(int cls) const {
  const fs::path dir = keypoint_dir.empty() ? root / "keypoints" : keypoint_dir;
  return dir / (std::string(ycb_class_name(cls)) + "_corners.txt");
}

ObjectModel load_object_model(const ModelPaths& paths, int cls) {
  KG_CHECK(cls >= 1 && cls <= kNumYcbObjects, "object model: class id ", cls, " out of range 1..",
           kNumYcbObjects);
  ObjectModel m;
  m.cls = cls;
  m.name = std::string(ycb_class_name(cls));
  m.points = read_model_points(paths, cls);
  m.keypoints = read_xyz_file(paths.keypoints(cls), 8);
  m.corners = read_xyz_file(paths.corners(cls), 8);
  m.center = m.corners.colwise().mean().transpose();
  return m;
}

ObjectModelSet::ObjectModelSet(const ModelPaths& paths, const std::vector<int>& classes) {
  std::vector<int> cl = classes;
  if (cl.empty())
    for (int c = 1; c <= kNumYcbObjects; ++c) cl.push_back(c);
  for (int c : cl) {
    models_[static_cast<size_t>(c - 1)] = load_object_model(paths, c);
    loaded_[static_cast<size_t>(c - 1)] = true;
  }
}

const ObjectModel& ObjectModelSet::get(int cls) const {
  KG_CHECK(has(cls), "object model of class ", cls, " was not loaded");
  return models_[static_cast<size_t>(cls - 1)];
}

double model_diameter(const Points3& pts) {
  double best = 0;
  for (Eigen::Index i = 0; i < pts.rows(); ++i)
    for (Eigen::Index j = i + 1; j < pts.rows(); ++j)
      best = std::max(best, (pts.row(i) - pts.row(j)).squaredNorm());
  return std::sqrt(best);
}

}  // namespace kg::data

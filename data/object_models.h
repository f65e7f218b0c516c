// Per-class object models of the YCB-Video layout (points.xyz, textured.obj via assimp, keypoint and corner
// files) and of a BOP root (models/obj_NNNNNN.ply, points sampled on its surface). Does not render meshes.
#pragma once

#include <array>
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/random.h"

namespace kg::data {

/// (M, 3) points in metres, object frame, one per row.
using Points3 = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;

/// Reads an ASCII "x y z" per line file (`models/<class>/points.xyz`, `{class}_8_kps.txt`,
/// `{class}_corners.txt`). Blank lines are skipped; extra columns are ignored. Throws kg::Error naming the
/// file (and line) when it is missing, a line has fewer than 3 numbers, a non-finite value or a coordinate
/// beyond kMaxModelCoordinate, or it holds no point, or (when expect_rows > 0) the number of rows differs.
Points3 read_xyz_file(const std::filesystem::path& path, int expect_rows = 0);

/// Largest |coordinate| read_xyz_file accepts, metres (a stray 1e30 is garbage in any unit).
inline constexpr double kMaxModelCoordinate = 1000.0;
/// Largest extent (diagonal of the bounding box) of an object model, metres: YCB objects span 5-35 cm, so a
/// model beyond it is in millimetres or centimetres (and every ADD would be off by that factor).
inline constexpr double kMaxModelExtent = 2.0;

/// Throws kg::Error naming `file` when the points span more than kMaxModelExtent (the unit check of training
/// and evaluation; `kgpose_data inspect` reports the same mistake as a warning).
void check_model_extent(const Points3& points, const std::string& file);

/// Writes points as "x y z" lines (atomic).
void write_xyz_file(const std::filesystem::path& path, const Points3& pts);

/// A triangle mesh read with assimp: all meshes of the file merged.
struct TriMesh {
  Points3 vertices;  ///< (V, 3) in the file's units (metres for YCB)
  Eigen::Matrix<int, Eigen::Dynamic, 3, Eigen::RowMajor> faces;  ///< (F, 3) vertex indices
  Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor> uv;  ///< (V, 2) texture coords, or 0 rows
  std::filesystem::path texture;                                 ///< diffuse texture (absolute), or empty
};

/// Reads `textured.obj` (or any assimp format), triangulated. Throws kg::Error naming the file when it is
/// missing, cannot be parsed, or has no triangle.
TriMesh read_mesh(const std::filesystem::path& path);

/// Where the per-class files live. keypoint_dir defaults to ROOT/keypoints when empty.
struct ModelPaths {
  std::filesystem::path root;
  std::filesystem::path keypoint_dir;
  /// A BOP root (data.kind: bop) when any is set: bop_obj_ids[k - 1] is the obj_id of class k (0: none).
  std::array<int, 21> bop_obj_ids{};
  bool bop() const;
  /// ROOT/models/<class>/points.xyz, or a BOP root's ROOT/models/obj_NNNNNN.ply (millimetres)
  std::filesystem::path points(int cls) const;
  std::filesystem::path mesh(int cls) const;       ///< ROOT/models/<class>/textured.obj
  std::filesystem::path keypoints(int cls) const;  ///< KP/<class>_8_kps.txt
  std::filesystem::path corners(int cls) const;    ///< KP/<class>_corners.txt
};

/// `n` points on the surface of the triangles (indices into positions), area-weighted, deterministic for
/// gen's state. Throws kg::Error when n <= 0, there is no triangle or the area is 0.
Points3 sample_triangle_surface(const std::vector<Eigen::Vector3f>& positions,
                                const std::vector<Eigen::Vector3i>& triangles, int n, Generator& gen);

/// Model points of a BOP model: as many as YCB-Video's points.xyz holds, sampled on the mesh surface (a
/// mesh's vertices may be few, e.g. a box's 8 corners) with a fixed seed per class.
inline constexpr int kBopModelPoints = 2620;
inline constexpr uint64_t kBopModelPointSeed = 0x80b9017;

/// The model points of class cls in metres: points.xyz (read_xyz_file), or for a BOP root kBopModelPoints
/// points on the surface of models/obj_NNNNNN.ply (millimetres). Throws kg::Error naming the file.
Points3 read_model_points(const ModelPaths& paths, int cls);

/// One class's model data.
struct ObjectModel {
  int cls = 0;             ///< 1..21
  std::string name;        ///< e.g. "002_master_chef_can"
  Points3 points;          ///< (M, 3) model points, metres
  Points3 keypoints;       ///< (8, 3) keypoints, object frame
  Points3 corners;         ///< (8, 3) axis-aligned box corners
  Eigen::Vector3d center;  ///< mean of the 8 corners (FFB6D's object centre, not the mesh centroid)
};

/// Loads points.xyz, the 8 keypoints and the corners of class `cls` (1..21). Throws kg::Error naming the
/// missing/bad file, or the class id when it is out of range.
ObjectModel load_object_model(const ModelPaths& paths, int cls);

/// The models of a set of classes, loaded once and shared read-only (thread-safe after construction).
class ObjectModelSet {
 public:
  ObjectModelSet() = default;
  /// Loads every class in `classes` (default: all 21).
  explicit ObjectModelSet(const ModelPaths& paths, const std::vector<int>& classes = {});
  /// Model of class cls; throws kg::Error when it was not loaded.
  const ObjectModel& get(int cls) const;
  bool has(int cls) const { return cls >= 1 && cls <= 21 && loaded_[cls - 1]; }

 private:
  std::array<ObjectModel, 21> models_{};
  std::array<bool, 21> loaded_{};
};

/// Largest distance between two model points (O(M²); about 3 ms for 2600 points).
double model_diameter(const Points3& pts);

}  // namespace kg::data

// Exact k-nearest-neighbour search in a uniform grid of cells, for the neighbour tables' point clouds and
// pixel maps (data/neighbours.cpp): faster there than a KD-tree (docs/decisions.md, "Data").
#pragma once

#include <cstdint>
#include <vector>

namespace kg::data {

/// A search index over n support points (n, 3) in a dense grid of cubic cells about as wide as the typical
/// distance to a point's k_hint-th neighbour, points sorted by cell. A query scans the cube of 3 x 3 x 3
/// cells around its own and widens it ring by ring until the k-th distance found is below the distance to the
/// cube's boundary. Points exactly at the origin (pixels without depth in FFB6D's pixel maps) are kept apart
/// so that they do not stretch the grid. The result is exact: the k nearest by squared distance, computed as
/// ((qx - x)^2 + (qy - y)^2) + (qz - z)^2 in float like nanoflann's L2 and knn_brute_force, nearest first
/// (the ranking is kernels().topk_scan's); ties between equidistant points are broken by the order of the
/// scan, as deterministic as the rest. The support points must be finite; the index keeps its own copy of
/// them.
class GridKnn {
 public:
  GridKnn(const float* points, int64_t n, int k_hint);

  /// Rows [begin, end) of the (nq, k) table for queries q (nq, 3): out[i * k + j], nearest first. k <= n.
  /// Queries may lie anywhere, also outside the points' bounding box. Thread-safe (const).
  void query_rows(const float* q, int64_t begin, int64_t end, int k, int64_t* out) const;

  int64_t size() const { return n_; }
  /// The grid's cell edge in metres and its cell counts (for tests and benchmarks).
  float cell() const { return h_; }
  int64_t num_cells() const { return static_cast<int64_t>(dim_[0]) * dim_[1] * dim_[2]; }

 private:
  int64_t n_ = 0;
  float lo_[3] = {0, 0, 0};
  float h_ = 1, inv_h_ = 1, face_tol_ = 0;
  int dim_[3] = {1, 1, 1};
  std::vector<int32_t> cell_start_;  // num_cells + 1 offsets into the sorted arrays
  std::vector<float> x_, y_, z_;     // points sorted by cell (the origin points excluded)
  std::vector<int32_t> id_;          // their indices in the input
  std::vector<int32_t> origin_ids_;  // indices of the points at exactly (0, 0, 0), ascending
};

}  // namespace kg::data

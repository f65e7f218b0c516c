// Exact k-NN search (data/grid_knn.h; a brute-force reference) and FFB6D's multi-scale neighbour /
// pixel↔point tables (facts.md §2.4). Index tables are int64, row-major; not differentiable.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace kg::data {

/// A row-major (rows, cols) int64 index table.
struct IndexTable {
  int64_t rows = 0, cols = 0;
  std::vector<int64_t> idx;  ///< rows·cols entries
  int64_t at(int64_t r, int64_t c) const { return idx[static_cast<size_t>(r * cols + c)]; }
};

/// For each of the nq query points (nq, 3) the k nearest of the ns support points (ns, 3), Euclidean,
/// nearest first (self included when a query equals a support point). A GridKnn index (uniform cells).
/// Ties between equidistant points are broken arbitrarily. Throws kg::Error when k > ns or k < 1.
/// `threads` > 1 splits the queries over that many std::threads (not OpenMP: this also runs inside the
/// DataLoader's workers, where the default 1 is right).
IndexTable knn(const float* support, int64_t ns, const float* query, int64_t nq, int k, int threads = 1);

/// The same result by exhaustive search (the test reference; O(ns·nq)).
IndexTable knn_brute_force(const float* support, int64_t ns, const float* query, int64_t nq, int k);

/// Settings of FFB6D's RandLA-Net tables for YCB.
struct NeighbourOptions {
  int k = 16;                                       ///< k_n
  int sub_ratio = 4;                                ///< each encoder layer keeps the first N/sub_ratio points
  std::array<int, 4> ds_rgb_stride = {4, 8, 8, 8};  ///< RGB feature stride of encoder stage i
  std::array<int, 3> up_rgb_stride = {4, 2, 2};     ///< RGB feature stride of decoder stage j
  /// Query threads per search (std::thread). 1 inside the DataLoader (its workers already run in parallel);
  /// more for single-frame use such as inference.
  int threads = 1;
};

/// All per-sample tables. Shapes for N = 12,800 and 480×640 in the comments.
struct NeighbourTables {
  std::array<std::vector<float>, 4> cld_xyz;  ///< (N_i, 3): 12800, 3200, 800, 200 points entering layer i
  std::array<int64_t, 4> n_points{};          ///< N_i
  std::array<IndexTable, 4> cld_nei_idx;      ///< (N_i, k) k-NN within layer i's points
  std::array<IndexTable, 4> cld_sub_idx;      ///< (N_i/4, k): the first N_i/4 rows of cld_nei_idx
  std::array<IndexTable, 4> cld_interp_idx;   ///< (N_i, 1): 1-NN of each point among the N_i/4 sub points
  std::array<IndexTable, 4>
      r2p_ds_nei_idx;  ///< (N_i/4, k): nearest pixels of the stride ds_rgb_stride[i] map
  std::array<IndexTable, 4> p2r_ds_nei_idx;  ///< (H/s·W/s, 1): 1-NN sub point of each such pixel
  std::array<IndexTable, 3>
      r2p_up_nei_idx;  ///< (N_{3-j}, k): nearest pixels of the stride up_rgb_stride[j] map
  std::array<IndexTable, 3> p2r_up_nei_idx;  ///< (H/s·W/s, 1): 1-NN point of cld_xyz[3-j] of each pixel
  /// Number of k-NN queries made (248,850 for the YCB shapes) and searches (22).
  int64_t num_queries = 0;
  int num_searches = 0;
};

/// Builds the tables from the sampled points (N, 3) (already shuffled; layers keep prefixes) and the
/// full-resolution xyz map (H·W, 3) row-major of height H, width W. Pixels with zero depth take part as
/// (0,0,0), as in FFB6D. Throws kg::Error when N is not divisible into the 4 layers (N/4^4 < 1) or a level
/// has fewer than k points.
NeighbourTables build_neighbour_tables(const float* points, int64_t n, const float* xyz_map, int H, int W,
                                       const NeighbourOptions& opt = {});

}  // namespace kg::data

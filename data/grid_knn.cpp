// GridKnn: counting sort of the points into cubic cells, ring-by-ring exact search.
#include "data/grid_knn.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/check.h"
#include "core/kernels/kernels.h"

namespace kg::data {

namespace {

// The squared distance in the order nanoflann's L2 and knn_brute_force add it.
inline float dist2(float qx, float qy, float qz, float x, float y, float z) {
  const float a = qx - x, b = qy - y, c = qz - z;
  const float ab = a * a + b * b;
  return ab + c * c;
}

// Cells per point at most (the grid's memory), and cells along one axis at most.
constexpr int64_t kMaxCellsPerPoint = 2;
constexpr int kMaxDim = 1024;

}  // namespace

GridKnn::GridKnn(const float* p, int64_t n, int k_hint) : n_(n) {
  KG_CHECK(n >= 1 && n < std::numeric_limits<int32_t>::max(), "GridKnn: expected 1 <= n < 2^31 points, got ",
           n);
  std::vector<int32_t> rest;
  rest.reserve(static_cast<size_t>(n));
  float hi[3] = {-std::numeric_limits<float>::infinity(), -std::numeric_limits<float>::infinity(),
                 -std::numeric_limits<float>::infinity()};
  for (int a = 0; a < 3; ++a) lo_[a] = std::numeric_limits<float>::infinity();
  for (int64_t i = 0; i < n; ++i) {
    const float* pi = p + 3 * i;
    KG_CHECK(std::isfinite(pi[0]) && std::isfinite(pi[1]) && std::isfinite(pi[2]), "GridKnn: support point ",
             i, " is not finite (", pi[0], ", ", pi[1], ", ", pi[2], ")");
    if (pi[0] == 0.f && pi[1] == 0.f && pi[2] == 0.f) {
      origin_ids_.push_back(static_cast<int32_t>(i));
      continue;
    }
    rest.push_back(static_cast<int32_t>(i));
    for (int a = 0; a < 3; ++a) lo_[a] = std::min(lo_[a], pi[a]), hi[a] = std::max(hi[a], pi[a]);
  }
  const auto m = static_cast<int64_t>(rest.size());
  if (m == 0) {
    for (float& l : lo_) l = 0;
    cell_start_.assign(2, 0);
    return;
  }
  // Cell edge: the radius holding k_hint points of a surface (depth-camera points lie on surfaces) spread
  // evenly over the bounding box's two largest extents; then coarser if the grid would have too many cells.
  float ext[3];
  for (int a = 0; a < 3; ++a) ext[a] = hi[a] - lo_[a];
  float e[3] = {ext[0], ext[1], ext[2]};
  std::sort(e, e + 3);
  const double kk = std::max(2, k_hint);
  double h = std::sqrt(std::max<double>(e[2], 1e-6) * std::max<double>(e[1], 1e-6) * kk / (M_PI * double(m)));
  h = std::max(h, 1e-6);
  const int64_t max_cells = std::max<int64_t>(64, kMaxCellsPerPoint * m);
  for (;;) {
    int64_t cells = 1;
    for (int a = 0; a < 3; ++a) {
      dim_[a] = static_cast<int>(std::min<double>(kMaxDim, std::floor(ext[a] / h) + 1));
      cells *= dim_[a];
    }
    if (cells <= max_cells) break;
    h *= std::cbrt(double(cells) / double(max_cells)) * 1.01;
  }
  h_ = static_cast<float>(h);
  inv_h_ = static_cast<float>(1.0 / h);
  // Cell bounds and point coordinates are rounded floats: a point may sit a few ulps across its cell's face.
  float amax = 0;
  for (int a = 0; a < 3; ++a) amax = std::max({amax, std::fabs(lo_[a]), std::fabs(hi[a])});
  face_tol_ = 16 * std::numeric_limits<float>::epsilon() * amax;
  // A point's cell: floor((p - lo) / h), clamped (rounding may put the largest coordinate one past the end).
  const auto cell_of = [&](const float* pi) {
    int c[3];
    for (int a = 0; a < 3; ++a)
      c[a] = std::min(dim_[a] - 1, std::max(0, static_cast<int>((pi[a] - lo_[a]) * inv_h_)));
    return (static_cast<int64_t>(c[2]) * dim_[1] + c[1]) * dim_[0] + c[0];
  };
  const int64_t cells = num_cells();
  cell_start_.assign(static_cast<size_t>(cells + 1), 0);
  std::vector<int64_t> cell(static_cast<size_t>(m));
  for (int64_t r = 0; r < m; ++r) {
    cell[static_cast<size_t>(r)] = cell_of(p + 3 * int64_t(rest[static_cast<size_t>(r)]));
    ++cell_start_[static_cast<size_t>(cell[static_cast<size_t>(r)] + 1)];
  }
  for (int64_t c = 0; c < cells; ++c)
    cell_start_[static_cast<size_t>(c + 1)] += cell_start_[static_cast<size_t>(c)];
  std::vector<int32_t> fill(cell_start_.begin(), cell_start_.end() - 1);
  x_.resize(static_cast<size_t>(m)), y_.resize(static_cast<size_t>(m)), z_.resize(static_cast<size_t>(m));
  id_.resize(static_cast<size_t>(m));
  for (int64_t r = 0; r < m; ++r) {  // stable: ascending input index within a cell
    const int32_t id = rest[static_cast<size_t>(r)];
    const auto slot = static_cast<size_t>(fill[static_cast<size_t>(cell[static_cast<size_t>(r)])]++);
    x_[slot] = p[3 * int64_t(id)], y_[slot] = p[3 * int64_t(id) + 1], z_[slot] = p[3 * int64_t(id) + 2];
    id_[slot] = id;
  }
}

void GridKnn::query_rows(const float* q, int64_t begin, int64_t end, int k, int64_t* out) const {
  KG_CHECK(k >= 1 && k <= n_, "GridKnn: k = ", k, " but ", n_, " support points");
  const KernelTable& kt = kernels();
  std::vector<float> ld(static_cast<size_t>(k));
  std::vector<int32_t> lpos(static_cast<size_t>(k));
  // One query's candidates, ring by ring: distances and point indices. The list (ld, lpos) holds positions in
  // them.
  std::vector<float> cd(static_cast<size_t>(n_));
  std::vector<int32_t> cid(static_cast<size_t>(n_));
  // Queries at the origin (pixels without depth) all have the same answer, and lie far from the grid: one
  // search.
  const int64_t* origin_row = nullptr;
  for (int64_t i = begin; i < end; ++i) {
    const float qx = q[3 * i], qy = q[3 * i + 1], qz = q[3 * i + 2];
    KG_CHECK(std::isfinite(qx) && std::isfinite(qy) && std::isfinite(qz), "knn: query point ", i,
             " is not finite (", qx, ", ", qy, ", ", qz, ")");
    int64_t* row = out + i * k;
    const bool at_origin = qx == 0.f && qy == 0.f && qz == 0.f;
    if (at_origin && origin_row) {
      std::copy(origin_row, origin_row + k, row);
      continue;
    }
    int64_t nc = 0, cnt = 0;
    // Appends sorted points [s, e) as candidates. k = 1 keeps the nearest directly (the first of equals, as
    // topk_scan would), in candidate slot 0.
    const auto take = [&](int64_t s, int64_t e) {
      if (k == 1) {
        for (int64_t t = s; t < e; ++t) {
          const auto u = static_cast<size_t>(t);
          const float d = dist2(qx, qy, qz, x_[u], y_[u], z_[u]);
          if (cnt == 0 || d < ld[0]) ld[0] = d, cid[0] = id_[u], lpos[0] = 0, cnt = 1;
        }
        return;
      }
      for (int64_t t = s; t < e; ++t, ++nc) {
        const auto u = static_cast<size_t>(t);
        cd[static_cast<size_t>(nc)] = dist2(qx, qy, qz, x_[u], y_[u], z_[u]);
        cid[static_cast<size_t>(nc)] = id_[u];
      }
    };
    // The k smallest so far, updated with the candidates from position `from` on.
    const auto rank = [&](int64_t from) {
      if (k > 1) cnt = kt.topk_scan(ld.data(), lpos.data(), cnt, k, cd.data() + from, nc - from, from, -1);
    };
    if (!x_.empty()) {
      const float qa[3] = {qx, qy, qz};
      int c[3];
      for (int a = 0; a < 3; ++a) {
        const float f = (qa[a] - lo_[a]) * inv_h_;
        c[a] = f <= 0 ? 0 : f >= float(dim_[a] - 1) ? dim_[a] - 1 : static_cast<int>(f);
      }
      // Ring r: the cells of the cube of half-width r around c that the cube of half-width r - 1 lacks.
      for (int r = 0;; ++r) {
        const int64_t from = nc;
        int c0[3], c1[3];
        bool all = true;
        for (int a = 0; a < 3; ++a) {
          c0[a] = std::max(0, c[a] - r), c1[a] = std::min(dim_[a] - 1, c[a] + r);
          all = all && c0[a] == 0 && c1[a] == dim_[a] - 1;
        }
        for (int z = c0[2]; z <= c1[2]; ++z)
          for (int y = c0[1]; y <= c1[1]; ++y) {
            const int64_t base = (static_cast<int64_t>(z) * dim_[1] + y) * dim_[0];
            const auto start = [&](int64_t cell) { return int64_t{cell_start_[static_cast<size_t>(cell)]}; };
            if (std::abs(z - c[2]) < r && std::abs(y - c[1]) < r) {  // inside in y and z: the two end cells
              if (c[0] - r >= 0) take(start(base + c[0] - r), start(base + c[0] - r + 1));
              if (c[0] + r < dim_[0]) take(start(base + c[0] + r), start(base + c[0] + r + 1));
            } else {
              take(start(base + c0[0]), start(base + c1[0] + 1));
            }
          }
        rank(from);
        if (all) break;
        if (cnt < k) continue;
        // Every point outside the cube lies beyond its faces that are inside the grid (none lies past the
        // grid). Done when the k-th distance is below that, less the faces' rounding (face_tol_) and a
        // relative margin for the distances' own.
        float margin = std::numeric_limits<float>::infinity();
        for (int a = 0; a < 3; ++a) {
          if (c0[a] > 0) margin = std::min(margin, qa[a] - (lo_[a] + float(c0[a]) * h_));
          if (c1[a] < dim_[a] - 1) margin = std::min(margin, lo_[a] + float(c1[a] + 1) * h_ - qa[a]);
        }
        margin -= face_tol_;
        if (margin > 0 && ld[static_cast<size_t>(k - 1)] < margin * margin * (1 - 1e-4f)) break;
      }
    }
    if (!origin_ids_.empty()) {  // all at one distance: the first k of them are all that can enter
      const float d0 = dist2(qx, qy, qz, 0.f, 0.f, 0.f);
      if (k == 1 && (cnt == 0 || d0 < ld[0])) ld[0] = d0, cid[0] = origin_ids_[0], lpos[0] = 0, cnt = 1;
      const int64_t from = nc;
      for (size_t o = 0; k > 1 && o < origin_ids_.size() && o < static_cast<size_t>(k); ++o, ++nc) {
        cd[static_cast<size_t>(nc)] = d0;
        cid[static_cast<size_t>(nc)] = origin_ids_[o];
      }
      rank(from);
    }
    KG_CHECK(cnt == k, "GridKnn: internal error, ", cnt, " of ", k, " neighbours found");
    for (int j = 0; j < k; ++j) row[j] = cid[static_cast<size_t>(lpos[static_cast<size_t>(j)])];
    if (at_origin) origin_row = row;
  }
}

}  // namespace kg::data

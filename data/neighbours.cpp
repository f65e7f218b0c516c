// Exact k-NN (GridKnn) and the per-sample table layout of FFB6D's RandLA-Net.
#include "data/neighbours.h"

#include <algorithm>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <numeric>
#include <thread>

#include "core/check.h"
#include "data/grid_knn.h"

namespace kg::data {

namespace {

// A search index with the queries split over std::threads (not OpenMP: this also runs inside the DataLoader's
// workers).
struct SearchIndex {
  GridKnn grid;
  SearchIndex(const float* p, int64_t n, int k_hint) : grid(p, n, k_hint) {}
  IndexTable query(const float* q, int64_t nq, int k, int threads) const {
    KG_CHECK(k >= 1 && k <= grid.size(), "knn: k = ", k, " but only ", grid.size(), " support points");
    IndexTable t;
    t.rows = nq;
    t.cols = k;
    t.idx.resize(static_cast<size_t>(nq * k));
    // Below a few thousand queries a thread costs more than it saves.
    const int nt = static_cast<int>(std::clamp<int64_t>(std::min<int64_t>(threads, nq / 2048), 1, 64));
    if (nt == 1) {
      grid.query_rows(q, 0, nq, k, t.idx.data());
      return t;
    }
    std::vector<std::thread> pool;
    std::exception_ptr err;
    std::mutex err_mu;
    for (int w = 0; w < nt; ++w)
      pool.emplace_back([&, w] {
        try {
          grid.query_rows(q, nq * w / nt, nq * (w + 1) / nt, k, t.idx.data());
        } catch (...) {
          std::lock_guard<std::mutex> lock(err_mu);
          err = std::current_exception();
        }
      });
    for (auto& th : pool) th.join();
    if (err) std::rethrow_exception(err);
    return t;
  }
};

}  // namespace

IndexTable knn(const float* support, int64_t ns, const float* query, int64_t nq, int k, int threads) {
  KG_CHECK(k >= 1 && k <= ns, "knn: k = ", k, " but only ", ns, " support points");
  return SearchIndex(support, ns, k).query(query, nq, k, threads);
}

IndexTable knn_brute_force(const float* support, int64_t ns, const float* query, int64_t nq, int k) {
  KG_CHECK(k >= 1 && k <= ns, "knn_brute_force: k = ", k, " but only ", ns, " support points");
  IndexTable t;
  t.rows = nq;
  t.cols = k;
  t.idx.resize(static_cast<size_t>(nq * k));
  std::vector<std::pair<float, int64_t>> d(static_cast<size_t>(ns));
  for (int64_t i = 0; i < nq; ++i) {
    const float* q = query + 3 * i;
    for (int64_t j = 0; j < ns; ++j) {
      const float* s = support + 3 * j;
      const float a = s[0] - q[0], b = s[1] - q[1], c = s[2] - q[2];
      d[static_cast<size_t>(j)] = {a * a + b * b + c * c, j};
    }
    std::partial_sort(d.begin(), d.begin() + k, d.end());
    for (int j = 0; j < k; ++j) t.idx[static_cast<size_t>(i * k + j)] = d[static_cast<size_t>(j)].second;
  }
  return t;
}

NeighbourTables build_neighbour_tables(const float* points, int64_t n, const float* xyz_map, int H, int W,
                                       const NeighbourOptions& opt) {
  const int r = opt.sub_ratio;
  KG_CHECK(r >= 2 && n / (int64_t(r) * r * r * r) >= 1, "neighbour tables: ", n,
           " points cannot be subsampled by ", r, " four times");
  NeighbourTables t;
  // Pixel maps per stride, and their search indices, built once and shared by all searches that use them.
  std::map<int, std::vector<float>> pix;
  std::map<int, std::unique_ptr<SearchIndex>> pix_index;
  auto pixels = [&](int s) -> std::vector<float>& {
    auto it = pix.find(s);
    if (it != pix.end()) return it->second;
    const int h = H / s, w = W / s;
    std::vector<float> out(static_cast<size_t>(h) * w * 3);
    for (int i = 0; i < h; ++i)
      for (int j = 0; j < w; ++j)
        std::copy_n(xyz_map + 3 * (int64_t(i * s) * W + j * s), 3, out.data() + 3 * (int64_t(i) * w + j));
    return pix[s] = std::move(out);
  };
  auto pixel_index = [&](int s) -> const SearchIndex& {
    auto& p = pixels(s);
    auto& tr = pix_index[s];
    if (!tr) tr = std::make_unique<SearchIndex>(p.data(), static_cast<int64_t>(p.size() / 3), opt.k);
    return *tr;
  };
  auto count = [&](const IndexTable& tab) {
    t.num_queries += tab.rows;
    ++t.num_searches;
  };

  std::vector<float> cur(points, points + 3 * n);
  std::unique_ptr<SearchIndex> cur_index = std::make_unique<SearchIndex>(cur.data(), n, opt.k);
  for (int i = 0; i < 4; ++i) {
    const int64_t ni = static_cast<int64_t>(cur.size() / 3), nsub = ni / r;
    KG_CHECK(ni >= opt.k, "neighbour tables: layer ", i, " has ", ni, " points, fewer than k = ", opt.k);
    t.cld_xyz[i] = cur;
    t.n_points[i] = ni;
    t.cld_nei_idx[i] = cur_index->query(cur.data(), ni, opt.k, opt.threads);
    count(t.cld_nei_idx[i]);
    IndexTable& sub = t.cld_sub_idx[i];
    sub.rows = nsub;
    sub.cols = opt.k;
    sub.idx.assign(t.cld_nei_idx[i].idx.begin(), t.cld_nei_idx[i].idx.begin() + nsub * opt.k);

    std::vector<float> sub_pts(cur.begin(), cur.begin() + 3 * nsub);
    auto sub_index = std::make_unique<SearchIndex>(sub_pts.data(), nsub, 1);
    t.cld_interp_idx[i] = sub_index->query(cur.data(), ni, 1, opt.threads);
    count(t.cld_interp_idx[i]);

    const int s = opt.ds_rgb_stride[static_cast<size_t>(i)];
    const SearchIndex& pindex = pixel_index(s);
    const auto& p = pixels(s);
    t.r2p_ds_nei_idx[i] = pindex.query(sub_pts.data(), nsub, opt.k, opt.threads);
    count(t.r2p_ds_nei_idx[i]);
    t.p2r_ds_nei_idx[i] = sub_index->query(p.data(), static_cast<int64_t>(p.size() / 3), 1, opt.threads);
    count(t.p2r_ds_nei_idx[i]);

    // The sub points are the next layer's points, searched for k neighbours (sub_index's cells suit one).
    cur = std::move(sub_pts);
    cur_index = std::make_unique<SearchIndex>(cur.data(), nsub, opt.k);
  }
  for (int j = 0; j < 3; ++j) {
    const std::vector<float>& pts = t.cld_xyz[static_cast<size_t>(3 - j)];
    const int64_t np = static_cast<int64_t>(pts.size() / 3);
    const int s = opt.up_rgb_stride[static_cast<size_t>(j)];
    const SearchIndex& pindex = pixel_index(s);
    const auto& p = pixels(s);
    t.r2p_up_nei_idx[j] = pindex.query(pts.data(), np, opt.k, opt.threads);
    count(t.r2p_up_nei_idx[j]);
    SearchIndex ct(pts.data(), np, 1);
    t.p2r_up_nei_idx[j] = ct.query(p.data(), static_cast<int64_t>(p.size() / 3), 1, opt.threads);
    count(t.p2r_up_nei_idx[j]);
  }
  return t;
}

}  // namespace kg::data

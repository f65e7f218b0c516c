// k-NN and FFB6D's neighbour tables against brute force.
#include <gtest/gtest.h>

#include "core/check.h"
#include "core/random.h"
#include "data/neighbours.h"

namespace kg::data {
namespace {

std::vector<float> random_cloud(int64_t n, uint64_t seed, double dup_fraction = 0) {
  Generator g(seed);
  std::vector<float> p(static_cast<size_t>(n * 3));
  for (auto& x : p) x = static_cast<float>(g.uniform(-1, 1));
  for (int64_t i = 0; i < static_cast<int64_t>(dup_fraction * static_cast<double>(n)); ++i)
    p[static_cast<size_t>(3 * i)] = p[static_cast<size_t>(3 * i + 1)] = p[static_cast<size_t>(3 * i + 2)] = 0;
  return p;
}

float d2(const float* a, const float* b) {
  return (a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2]);
}

// Same neighbour distances as brute force (indices may differ only among equidistant points).
void expect_same_knn(const IndexTable& got, const IndexTable& ref, const float* s, const float* q) {
  ASSERT_EQ(got.rows, ref.rows);
  ASSERT_EQ(got.cols, ref.cols);
  for (int64_t i = 0; i < got.rows; ++i)
    for (int64_t j = 0; j < got.cols; ++j) {
      const float dg = d2(s + 3 * got.at(i, j), q + 3 * i), dr = d2(s + 3 * ref.at(i, j), q + 3 * i);
      ASSERT_NEAR(dg, dr, 1e-6f) << "query " << i << " rank " << j;
    }
}

TEST(Neighbours, KnnMatchesBruteForceIncludingDuplicates) {
  const auto s = random_cloud(2000, 1, 0.2), q = random_cloud(500, 2);
  expect_same_knn(knn(s.data(), 2000, q.data(), 500, 16), knn_brute_force(s.data(), 2000, q.data(), 500, 16),
                  s.data(), q.data());
  // Self-query: each point is its own nearest neighbour (distance 0).
  const auto t = knn(s.data(), 2000, s.data(), 2000, 1);
  for (int64_t i = 0; i < 2000; ++i) EXPECT_EQ(d2(s.data() + 3 * t.at(i, 0), s.data() + 3 * i), 0.0f);
  EXPECT_THROW(knn(s.data(), 10, q.data(), 1, 11), kg::Error);
}

TEST(Neighbours, TablesMatchBruteForceAndFfb6dShapes) {
  const int H = 48, W = 64;
  const int64_t N = 1024;
  auto xyz = random_cloud(H * W, 5, 0.1);  // 10% zero-depth pixels at the origin, as FFB6D keeps them
  const auto pts = random_cloud(N, 6);
  NeighbourOptions opt;
  const NeighbourTables t = build_neighbour_tables(pts.data(), N, xyz.data(), H, W, opt);
  EXPECT_EQ(t.num_searches, 22);
  const int64_t expect_points[4] = {1024, 256, 64, 16};
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(t.n_points[i], expect_points[i]);
    EXPECT_EQ(t.cld_nei_idx[i].rows, expect_points[i]);
    EXPECT_EQ(t.cld_sub_idx[i].rows, expect_points[i] / 4);
    EXPECT_EQ(t.cld_interp_idx[i].cols, 1);
    // The layer's points are the prefix of the sampled points.
    for (int64_t k = 0; k < 3 * expect_points[i]; ++k) ASSERT_EQ(t.cld_xyz[i][k], pts[k]);
    const float* cur = t.cld_xyz[i].data();
    expect_same_knn(t.cld_nei_idx[i], knn_brute_force(cur, expect_points[i], cur, expect_points[i], 16), cur,
                    cur);
    expect_same_knn(t.cld_interp_idx[i], knn_brute_force(cur, expect_points[i] / 4, cur, expect_points[i], 1),
                    cur, cur);
    for (int64_t k = 0; k < t.cld_sub_idx[i].rows * 16; ++k)
      ASSERT_EQ(t.cld_sub_idx[i].idx[k], t.cld_nei_idx[i].idx[k]);
    // Pixel tables at stride s: the map keeps pixel (s·r, s·c).
    const int s = opt.ds_rgb_stride[i], h = H / s, w = W / s;
    std::vector<float> pix;
    for (int r = 0; r < h; ++r)
      for (int c = 0; c < w; ++c)
        pix.insert(pix.end(), &xyz[3 * (r * s * W + c * s)], &xyz[3 * (r * s * W + c * s)] + 3);
    const int64_t ns = expect_points[i] / 4;
    expect_same_knn(t.r2p_ds_nei_idx[i], knn_brute_force(pix.data(), h * w, cur, ns, 16), pix.data(), cur);
    expect_same_knn(t.p2r_ds_nei_idx[i], knn_brute_force(cur, ns, pix.data(), h * w, 1), cur, pix.data());
  }
  for (int j = 0; j < 3; ++j) {
    const float* cur = t.cld_xyz[3 - j].data();
    const int64_t np = t.n_points[3 - j];
    const int s = opt.up_rgb_stride[j], h = H / s, w = W / s;
    std::vector<float> pix;
    for (int r = 0; r < h; ++r)
      for (int c = 0; c < w; ++c)
        pix.insert(pix.end(), &xyz[3 * (r * s * W + c * s)], &xyz[3 * (r * s * W + c * s)] + 3);
    EXPECT_EQ(t.p2r_up_nei_idx[j].rows, h * w);
    expect_same_knn(t.r2p_up_nei_idx[j], knn_brute_force(pix.data(), h * w, cur, np, 16), pix.data(), cur);
    expect_same_knn(t.p2r_up_nei_idx[j], knn_brute_force(cur, np, pix.data(), h * w, 1), cur, pix.data());
  }
}

TEST(Neighbours, YcbShapesGiveFfb6dQueryCount) {
  const int H = 480, W = 640;
  const int64_t N = 12800;
  const auto xyz = random_cloud(H * W, 9, 0.05), pts = random_cloud(N, 10);
  const NeighbourTables t = build_neighbour_tables(pts.data(), N, xyz.data(), H, W);
  EXPECT_EQ(t.num_queries, 248850);  // facts.md §2.4: 22 searches, 248,850 queries
  EXPECT_EQ(t.num_searches, 22);
  EXPECT_EQ(t.p2r_up_nei_idx[2].rows, 240 * 320);
  EXPECT_EQ(t.r2p_ds_nei_idx[3].rows, 50);
  // Query threads change nothing.
  NeighbourOptions two;
  two.threads = 2;
  const NeighbourTables t2 = build_neighbour_tables(pts.data(), N, xyz.data(), H, W, two);
  for (int j = 0; j < 3; ++j) EXPECT_EQ(t2.p2r_up_nei_idx[j].idx, t.p2r_up_nei_idx[j].idx) << j;
  for (int i = 0; i < 4; ++i) EXPECT_EQ(t2.cld_nei_idx[i].idx, t.cld_nei_idx[i].idx) << i;
}

}  // namespace
}  // namespace kg::data

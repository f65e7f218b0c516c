// GridKnn against exhaustive search on the clouds it meets (surfaces from a depth image, pixel maps with
// pixels at the origin) and on the ones that stress its ring search: queries far outside the grid, clusters
// far apart, a line, identical points, one far outlier, k = n, a single point.
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "core/check.h"
#include "core/random.h"
#include "data/grid_knn.h"
#include "data/neighbours.h"

namespace kg::data {
namespace {

float d2(const float* a, const float* b) {
  const float x = a[0] - b[0], y = a[1] - b[1], z = a[2] - b[2];
  const float xy = x * x + y * y;
  return xy + z * z;
}

// The same distances, rank by rank, as the brute force (indices may differ only between equidistant points),
// and every index a valid, distinct support point.
void expect_exact(const GridKnn& g, const std::vector<float>& s, const std::vector<float>& q, int k,
                  const char* what) {
  const int64_t ns = static_cast<int64_t>(s.size() / 3), nq = static_cast<int64_t>(q.size() / 3);
  std::vector<int64_t> got(static_cast<size_t>(nq * k), -1);
  g.query_rows(q.data(), 0, nq, k, got.data());
  const IndexTable ref = knn_brute_force(s.data(), ns, q.data(), nq, k);
  for (int64_t i = 0; i < nq; ++i) {
    for (int j = 0; j < k; ++j) {
      const int64_t a = got[static_cast<size_t>(i * k + j)];
      ASSERT_TRUE(a >= 0 && a < ns) << what << ": query " << i << " rank " << j << " index " << a;
      for (int j2 = 0; j2 < j; ++j2)
        ASSERT_NE(got[static_cast<size_t>(i * k + j2)], a) << what << ": repeated";
      ASSERT_EQ(d2(&s[3 * a], &q[3 * i]), d2(&s[3 * ref.at(i, j)], &q[3 * i]))
          << what << ": query " << i << " rank " << j << " (k = " << k << ")";
    }
  }
}

// A 64 x 48 depth image: a tilted table at ~1.2 m with a box on it, back-projected (f = 100), 20 % of the
// pixels without depth at the origin (as FFB6D's pixel maps keep them).
std::vector<float> pixel_map(Generator& g, bool holes) {
  std::vector<float> p;
  for (int v = 0; v < 48; ++v)
    for (int u = 0; u < 64; ++u) {
      if (holes && g.uniform() < 0.2) {
        p.insert(p.end(), {0.f, 0.f, 0.f});
        continue;
      }
      const float z = 1.2f + 0.004f * v - ((u > 20 && u < 40 && v > 15 && v < 35) ? 0.15f : 0.f);
      p.insert(p.end(), {(u - 32) * z / 100.f, (v - 24) * z / 100.f, z});
    }
  return p;
}

std::vector<float> subset(const std::vector<float>& p, int64_t n, Generator& g) {
  std::vector<float> out;
  const int64_t np = static_cast<int64_t>(p.size() / 3);
  for (int64_t i = 0; i < n; ++i) {
    const int64_t j = static_cast<int64_t>(g.randint(static_cast<uint64_t>(np)));
    out.insert(out.end(), p.begin() + 3 * j, p.begin() + 3 * j + 3);
  }
  return out;
}

TEST(GridKnn, DepthImageCloudsAndPixelMapsMatchBruteForce) {
  Generator g(11);
  const auto map = pixel_map(g, true), clean = pixel_map(g, false);
  auto points = subset(clean, 600, g);
  for (int k : {1, 2, 16}) {
    expect_exact(GridKnn(points.data(), 600, k), points, points, k, "points, self");
    expect_exact(GridKnn(map.data(), 64 * 48, k), map, points, k, "pixel map <- points");
    expect_exact(GridKnn(points.data(), 600, k), points, map, k, "points <- pixel map (origin queries too)");
  }
  // A grid built for one k answers any other k.
  expect_exact(GridKnn(points.data(), 600, 1), points, points, 16, "k_hint 1, k 16");
  expect_exact(GridKnn(points.data(), 600, 16), points, map, 1, "k_hint 16, k 1");
}

TEST(GridKnn, HardCloudsMatchBruteForce) {
  Generator g(12);
  const auto uniform = [&](int64_t n, float lo, float hi) {
    std::vector<float> p(static_cast<size_t>(3 * n));
    for (auto& x : p) x = static_cast<float>(g.uniform(lo, hi));
    return p;
  };
  // Two tight clusters 10 m apart, queries between, around and far away.
  auto two = uniform(300, -0.05f, 0.05f);
  for (size_t i = 0; i < 450; i += 3) two[i] += 10.f;
  auto q = uniform(100, -2.f, 12.f);
  q.insert(q.end(), {0.f, 0.f, 0.f, 5.f, 0.f, 0.f, -100.f, 50.f, 3.f, 1e4f, -1e4f, 1e4f});
  for (int k : {1, 16}) expect_exact(GridKnn(two.data(), 300, k), two, q, k, "two clusters");
  // Points on a line (a degenerate bounding box), and one far outlier stretching the grid.
  std::vector<float> line;
  for (int i = 0; i < 500; ++i) line.insert(line.end(), {0.01f * i, 0.5f, 1.f});
  expect_exact(GridKnn(line.data(), 500, 16), line, uniform(50, -1.f, 6.f), 16, "line");
  auto outlier = uniform(400, 0.9f, 1.1f);
  outlier.insert(outlier.end(), {300.f, -200.f, 900.f});
  expect_exact(GridKnn(outlier.data(), 401, 16), outlier, uniform(80, 0.8f, 1.2f), 16, "outlier");
  // Identical points (all ties), some at the origin, k = n; and a single point.
  std::vector<float> same;
  for (int i = 0; i < 40; ++i)
    same.insert(same.end(), i % 4 ? std::initializer_list<float>{0.3f, 0.2f, 1.f}
                                  : std::initializer_list<float>{0.f, 0.f, 0.f});
  expect_exact(GridKnn(same.data(), 40, 16), same, uniform(20, -1.f, 1.f), 40, "identical, k = n");
  expect_exact(GridKnn(same.data(), 40, 16), same, uniform(20, -1.f, 1.f), 7, "identical");
  const std::vector<float> one = {0.4f, -0.1f, 0.9f};
  expect_exact(GridKnn(one.data(), 1, 16), one, uniform(10, -1.f, 1.f), 1, "one point");
  // Only points at the origin.
  const std::vector<float> zeros(30, 0.f);
  expect_exact(GridKnn(zeros.data(), 10, 4), zeros, uniform(5, -1.f, 1.f), 4, "all at the origin");
}

// Random clouds of every size and spread, far from the origin (where a float's ulp is a good part of the
// spacing: the stop test's rounding margins), with duplicates and origin points, against brute force.
TEST(GridKnn, RandomCloudsMatchBruteForce) {
  Generator g(13);
  for (int trial = 0; trial < 60; ++trial) {
    const int64_t n = 1 + static_cast<int64_t>(g.randint(400));
    const double scale = std::pow(10.0, g.uniform(-3, 2)),
                 offset = trial % 3 == 0 ? 0 : std::pow(10.0, g.uniform(0, 3));
    const bool flat = trial % 2 == 0;  // a surface (z from x and y) or a volume
    std::vector<float> s;
    for (int64_t i = 0; i < n; ++i) {
      const double x = g.uniform(-1, 1), y = g.uniform(-1, 1);
      const double z = flat ? 0.3 * std::sin(3 * x) + 0.2 * y : g.uniform(-1, 1);
      s.insert(s.end(), {static_cast<float>(offset + scale * x), static_cast<float>(offset + scale * y),
                         static_cast<float>(offset + scale * z)});
    }
    for (int64_t i = 0; i + 5 < n; i += 5)  // duplicates and points at the origin
      std::copy(s.begin() + 3 * i, s.begin() + 3 * i + 3, s.begin() + 3 * (i + 1));
    if (n > 10) std::fill(s.begin() + 3 * (n / 2), s.begin() + 3 * (n / 2) + 6, 0.f);
    std::vector<float> q(s.begin(), s.begin() + 3 * std::min<int64_t>(n, 50));
    for (int i = 0; i < 30; ++i) {
      const double r = i < 20 ? 1.5 : 50.0;  // near the cloud, and far outside it
      q.insert(q.end(), {static_cast<float>(offset + scale * g.uniform(-r, r)),
                         static_cast<float>(offset + scale * g.uniform(-r, r)),
                         static_cast<float>(offset + scale * g.uniform(-r, r))});
    }
    q.insert(q.end(), {0.f, 0.f, 0.f});
    const int k = 1 + static_cast<int>(g.randint(static_cast<uint64_t>(std::min<int64_t>(n, 20))));
    const int k_hint = trial % 4 == 0 ? 1 : 16;
    expect_exact(GridKnn(s.data(), n, k_hint), s, q, k, ("trial " + std::to_string(trial)).c_str());
  }
}

TEST(GridKnn, RejectsNonFiniteInputAndBadK) {
  std::vector<float> p = {0.1f, 0.2f, 1.f, 0.3f, 0.2f, 1.f};
  const GridKnn g(p.data(), 2, 1);
  std::vector<int64_t> out(3);
  EXPECT_THROW(g.query_rows(p.data(), 0, 1, 3, out.data()), kg::Error);  // k > n
  const std::vector<float> bad_q = {NAN, 0.f, 1.f};
  EXPECT_THROW(g.query_rows(bad_q.data(), 0, 1, 1, out.data()), kg::Error);
  p[4] = INFINITY;
  EXPECT_THROW(GridKnn(p.data(), 2, 1), kg::Error);
}

}  // namespace
}  // namespace kg::data

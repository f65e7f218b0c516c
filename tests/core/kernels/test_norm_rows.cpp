// The normalisation row kernels (kernel table norm_stats, norm_grad_stats, norm_affine, norm_combine) of
// every ISA against plain double loops, at odd lengths around the vector widths and the 1024-value blocks,
// with pointers misaligned by one float, in place, and with data whose mean is large against its spread.
// Tolerances are float rounding bounds: u = 2^-24 times the sum of the magnitudes of the terms, times the
// number of roundings a term can see (blocked float sums: <= 64 adds per lane plus the fold, hence 80 u).
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "core/kernels/kernels.h"
#include "kernel_test_util.h"

namespace kg {
namespace {

constexpr double kU = 1.0 / (1 << 24);  // float unit roundoff

const std::vector<int64_t>& norm_sizes() {
  static const std::vector<int64_t> sizes = {1,  2,  7,   8,    9,    15,   16,   17,   31,   32,   33,  47,
                                             63, 65, 300, 1023, 1024, 1025, 2047, 2048, 2049, 3001, 4099};
  return sizes;
}

/// n floats from N(mean, 1) (mean 4000: the large-mean case) or U(-1, 2) (mean < 0 selects it).
std::vector<float> row_data(int64_t n, double mean, uint32_t seed) {
  if (mean < 0) return test::random_floats(n, -1, 2, seed);
  std::mt19937 rng(seed);
  std::normal_distribution<double> d(mean, 1.0);
  std::vector<float> v(static_cast<size_t>(n));
  for (auto& x : v) x = static_cast<float>(d(rng));
  return v;
}

class KernelsNorm : public ::testing::TestWithParam<Isa> {
 protected:
  void SetUp() override {
    if (!isa_supported(GetParam()))
      GTEST_SKIP() << isa_name(GetParam()) << " not supported on this CPU/build";
  }
};

TEST_P(KernelsNorm, StatsMatchDoubleLoops) {
  const KernelTable& t = kernels_for(GetParam());
  uint32_t seed = 10;
  for (const double mean : {-1.0, 4000.0})
    for (const int64_t n : norm_sizes()) {
      const auto x = row_data(n, mean, seed++);
      // A shift off the data (uniform case) exposes a tail that adds masked-off lanes as 0 - shift.
      const float shift = mean < 0 ? 0.3f : x[0];
      double e1 = 0, e2 = 0, a1 = 0;
      for (const float v : x) {
        const double d = static_cast<double>(v) - shift;
        e1 += d;
        e2 += d * d;
        a1 += std::fabs(d);
      }
      const test::Misaligned mx(x);
      const NormSums got = t.norm_stats(mx.p, shift, n);
      SCOPED_TRACE("n=" + std::to_string(n) + " mean=" + std::to_string(mean));
      EXPECT_NEAR(got.s1, e1, 80 * kU * a1);
      EXPECT_NEAR(got.s2, e2, 80 * kU * e2);
      if (mean > 0 && n >= 1000) {
        // The shifted one-pass variance keeps f32 data with mean 4000, std 1 at f64 accuracy.
        double m = 0, v2 = 0;
        for (const float v : x) m += v;
        m /= static_cast<double>(n);
        for (const float v : x) v2 += (v - m) * (v - m);
        const double var_exact = v2 / static_cast<double>(n);
        const double var = got.s2 / static_cast<double>(n) - std::pow(got.s1 / static_cast<double>(n), 2);
        EXPECT_NEAR(var, var_exact, 3e-6 * var_exact);
      }
    }
}

TEST_P(KernelsNorm, GradStatsMatchDoubleLoops) {
  const KernelTable& t = kernels_for(GetParam());
  uint32_t seed = 100;
  for (const double mean : {-1.0, 4000.0})
    for (const int64_t n : norm_sizes()) {
      const auto x = row_data(n, mean, seed++);
      const auto gy = test::random_floats(n, -1, 1, seed++);
      const float m = mean < 0 ? 0.4f : static_cast<float>(mean + 0.123);
      double sg = 0, sgx = 0, ag = 0, agx = 0;
      for (int64_t i = 0; i < n; ++i) {
        const double g = gy[static_cast<size_t>(i)], d = static_cast<double>(x[static_cast<size_t>(i)]) - m;
        sg += g;
        sgx += g * d;
        ag += std::fabs(g);
        agx += std::fabs(g * d);
      }
      const test::Misaligned mx(x), mg(gy);
      const NormSums got = t.norm_grad_stats(mx.p, mg.p, m, n);
      SCOPED_TRACE("n=" + std::to_string(n) + " mean=" + std::to_string(mean));
      EXPECT_NEAR(got.s1, sg, 80 * kU * ag);
      EXPECT_NEAR(got.s2, sgx, 80 * kU * agx);
    }
}

// Checks n outputs against want[i] within tol * bound[i]; the first failure is reported.
void expect_rows(const float* got, const std::vector<double>& want, const std::vector<double>& bound,
                 double tol, const std::string& what) {
  for (size_t i = 0; i < want.size(); ++i)
    if (!(std::fabs(got[i] - want[i]) <= tol * bound[i])) {
      ADD_FAILURE() << what << " i=" << i << " got " << got[i] << " want " << want[i];
      return;
    }
}

TEST_P(KernelsNorm, AffineMatchesDoubleLoopsMisalignedInPlace) {
  const KernelTable& t = kernels_for(GetParam());
  uint32_t seed = 200;
  for (const double mean : {-1.0, 4000.0})
    for (const int64_t n : norm_sizes()) {
      const auto x = row_data(n, mean, seed++);
      const float m = mean < 0 ? 0.4f : x[0], a = 1.7f, c = -0.6f;
      std::vector<double> want(x.size()), bound(x.size());
      for (size_t i = 0; i < x.size(); ++i) {
        const double ad = static_cast<double>(a) * (static_cast<double>(x[i]) - m);
        want[i] = ad + c;
        bound[i] = std::fabs(ad) + std::fabs(c);
      }
      const std::string what = std::string(isa_name(t.isa)) + " affine n=" + std::to_string(n);
      test::Misaligned mx(x), my(std::vector<float>(x.size(), 0.f));
      t.norm_affine(my.p, mx.p, m, a, c, n);
      expect_rows(my.p, want, bound, 4 * kU, what + " misaligned");
      EXPECT_EQ(my.p[n], 0.f) << what << " wrote past the end";
      t.norm_affine(mx.p, mx.p, m, a, c, n);
      expect_rows(mx.p, want, bound, 4 * kU, what + " in place");
    }
}

TEST_P(KernelsNorm, CombineMatchesDoubleLoopsMisalignedInPlace) {
  const KernelTable& t = kernels_for(GetParam());
  uint32_t seed = 300;
  for (const double mean : {-1.0, 4000.0})
    for (const int64_t n : norm_sizes()) {
      const auto x = row_data(n, mean, seed++);
      const auto gy = test::random_floats(n, -1, 1, seed++);
      const float m = mean < 0 ? 0.4f : x[0], k1 = 0.8f, k2 = -1.3f, k3 = 0.25f;
      std::vector<double> want(x.size()), bound(x.size());
      for (size_t i = 0; i < x.size(); ++i) {
        const double t1 = static_cast<double>(k1) * gy[i];
        const double t2 = static_cast<double>(k2) * (static_cast<double>(x[i]) - m);
        want[i] = t1 + t2 + k3;
        bound[i] = std::fabs(t1) + std::fabs(t2) + std::fabs(k3);
      }
      const std::string what = std::string(isa_name(t.isa)) + " combine n=" + std::to_string(n);
      test::Misaligned mx(x), mg(gy), md(std::vector<float>(x.size(), 0.f));
      t.norm_combine(md.p, mx.p, mg.p, m, k1, k2, k3, n);
      expect_rows(md.p, want, bound, 5 * kU, what + " misaligned");
      EXPECT_EQ(md.p[n], 0.f) << what << " wrote past the end";
      test::Misaligned ix(x), ig(gy);
      t.norm_combine(ix.p, ix.p, mg.p, m, k1, k2, k3, n);  // dx == x
      expect_rows(ix.p, want, bound, 5 * kU, what + " in place on x");
      t.norm_combine(ig.p, mx.p, ig.p, m, k1, k2, k3, n);  // dx == gy
      expect_rows(ig.p, want, bound, 5 * kU, what + " in place on gy");
    }
}

TEST_P(KernelsNorm, EmptyRows) {
  const KernelTable& t = kernels_for(GetParam());
  const NormSums s = t.norm_stats(nullptr, 5.f, 0), g = t.norm_grad_stats(nullptr, nullptr, 5.f, 0);
  EXPECT_EQ(s.s1, 0.0);
  EXPECT_EQ(s.s2, 0.0);
  EXPECT_EQ(g.s1, 0.0);
  EXPECT_EQ(g.s2, 0.0);
  t.norm_affine(nullptr, nullptr, 0.f, 1.f, 1.f, 0);
  t.norm_combine(nullptr, nullptr, nullptr, 0.f, 1.f, 1.f, 1.f, 0);
}

INSTANTIATE_TEST_SUITE_P(AllIsas, KernelsNorm, ::testing::ValuesIn(test::kAllIsas),
                         [](const auto& info) { return std::string(isa_name(info.param)); });

}  // namespace
}  // namespace kg

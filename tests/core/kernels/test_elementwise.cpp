// Every elementwise/reduction entry of every ISA's table against the ref templates (f32), at n in
// {1, W-1, W, W+1, 3W+5, 1000}, with pointers misaligned by one float, and in place (y == first input).
// Tolerances: exact IEEE ops must match bit for bit; approximations state their bound next to the entry
// (max relative error, measured values printed as "max_rel" lines and recorded in docs/kernels.md).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <functional>
#include <iostream>
#include <limits>
#include <string>
#include <vector>

#include "core/kernels/kernels.h"
#include "core/kernels/ref/elementwise.h"
#include "kernel_test_util.h"

namespace kg {
namespace {

struct Tol {
  double rel = 0, abs = 0;  // both 0: bitwise equality (NaN == NaN)
};

bool close(float got, float want, Tol t, double* rel_seen) {
  if (std::isnan(want) || std::isnan(got)) return std::isnan(want) && std::isnan(got);
  if (t.rel == 0 && t.abs == 0) return std::memcmp(&got, &want, sizeof(float)) == 0;
  if (std::isinf(want) || std::isinf(got)) return got == want;
  const double d = std::fabs(double(got) - double(want));
  const double rel = d / std::max(std::fabs(double(want)), 1e-30);
  if (d > t.abs) *rel_seen = std::max(*rel_seen, rel);
  return d <= t.abs + t.rel * std::fabs(double(want));
}

using Runner = std::function<void(const KernelTable&, float* y, const float* a, const float* b, int64_t n)>;
using RefRunner = std::function<void(float* y, const float* a, const float* b, int64_t n)>;

struct Case {
  std::string name;
  float lo_a, hi_a, lo_b, hi_b;
  Tol tol;
  Runner run;
  RefRunner ref;
  bool in_place = true;  // may y alias the first input
};

#define KG_BIN(op) \
  [](const KernelTable& t, float* y, const float* a, const float* b, int64_t n) { t.op(y, a, b, n); }
#define KG_BIN_REF(op) \
  [](float* y, const float* a, const float* b, int64_t n) { ref::op##_ref<float>(y, a, b, n); }
#define KG_UN(op) \
  [](const KernelTable& t, float* y, const float* a, const float*, int64_t n) { t.op(y, a, n); }
#define KG_UN_REF(op) [](float* y, const float* a, const float*, int64_t n) { ref::op##_ref<float>(y, a, n); }
#define KG_SC(op) \
  [](const KernelTable& t, float* y, const float* a, const float*, int64_t n) { t.op(y, a, 0.37f, n); }
#define KG_SC_REF(op) \
  [](float* y, const float* a, const float*, int64_t n) { ref::op##_ref<float>(y, a, 0.37f, n); }

std::vector<Case> cases() {
  const Tol exact{};
  return {
      {"add", -10, 10, -10, 10, exact, KG_BIN(add), KG_BIN_REF(add)},
      {"sub", -10, 10, -10, 10, exact, KG_BIN(sub), KG_BIN_REF(sub)},
      {"mul", -10, 10, -10, 10, exact, KG_BIN(mul), KG_BIN_REF(mul)},
      {"div", -10, 10, 0.5f, 2, exact, KG_BIN(div), KG_BIN_REF(div)},
      {"maximum", -10, 10, -10, 10, exact, KG_BIN(maximum), KG_BIN_REF(maximum)},
      {"minimum", -10, 10, -10, 10, exact, KG_BIN(minimum), KG_BIN_REF(minimum)},
      {"add_scalar", -10, 10, 0, 0, exact, KG_SC(add_scalar), KG_SC_REF(add_scalar)},
      {"mul_scalar", -10, 10, 0, 0, exact, KG_SC(mul_scalar), KG_SC_REF(mul_scalar)},
      // axpy: SIMD uses one fused multiply-add, the ref rounds twice.
      {"axpy", -10, 10, 0, 0, Tol{2e-6, 1e-6}, KG_SC(axpy), KG_SC_REF(axpy), false},
      {"neg", -10, 10, 0, 0, exact, KG_UN(neg), KG_UN_REF(neg)},
      {"exp", -87, 88, 0, 0, Tol{4e-7, 0}, KG_UN(exp), KG_UN_REF(exp)},
      {"log", 1e-3f, 1e3f, 0, 0, Tol{4e-7, 1e-7}, KG_UN(log), KG_UN_REF(log)},
      {"sqrt", 0, 100, 0, 0, exact, KG_UN(sqrt), KG_UN_REF(sqrt)},
      {"abs", -10, 10, 0, 0, exact, KG_UN(abs), KG_UN_REF(abs)},
      {"relu", -10, 10, 0, 0, exact, KG_UN(relu), KG_UN_REF(relu)},
      {"sigmoid", -30, 30, 0, 0, Tol{1e-6, 0}, KG_UN(sigmoid), KG_UN_REF(sigmoid)},
      {"tanh", -10, 10, 0, 0, Tol{1e-6, 0}, KG_UN(tanh), KG_UN_REF(tanh)},
      {"mish", -20, 25, 0, 0, Tol{1e-6, 1e-12}, KG_UN(mish), KG_UN_REF(mish)},
      {"relu_backward", -10, 10, -10, 10, exact, KG_BIN(relu_backward), KG_BIN_REF(relu_backward)},
      {"leaky_relu", -10, 10, 0, 0, exact, KG_SC(leaky_relu), KG_SC_REF(leaky_relu)},
      {"leaky_relu_backward", -10, 10, -10, 10, exact,
       [](const KernelTable& t, float* y, const float* a, const float* b, int64_t n) {
         t.leaky_relu_backward(y, a, b, 0.2f, n);
       },
       [](float* y, const float* a, const float* b, int64_t n) {
         ref::leaky_relu_backward_ref<float>(y, a, b, 0.2f, n);
       }},
      {"sigmoid_backward", 0, 1, -10, 10, exact, KG_BIN(sigmoid_backward), KG_BIN_REF(sigmoid_backward)},
      {"tanh_backward", -1, 1, -10, 10, exact, KG_BIN(tanh_backward), KG_BIN_REF(tanh_backward)},
      // mish'(x) crosses zero near x = -1.19, hence the absolute part.
      {"mish_backward", -20, 25, -2, 2, Tol{2e-6, 2e-7}, KG_BIN(mish_backward), KG_BIN_REF(mish_backward)},
  };
}

class KernelsElementwise : public ::testing::TestWithParam<Isa> {
 protected:
  void SetUp() override {
    if (!isa_supported(GetParam()))
      GTEST_SKIP() << isa_name(GetParam()) << " not supported on this CPU/build";
  }
};

// One case at one size: aligned, misaligned, and in place; returns the largest relative error seen.
double check_case(const Case& c, const KernelTable& t, int64_t n, uint32_t seed) {
  const auto a = test::random_floats(n, c.lo_a, c.hi_a, seed);
  const auto b = test::random_floats(n, c.lo_b, c.hi_b, seed + 1);
  auto yinit = test::random_floats(n, -1, 1, seed + 2);  // axpy accumulates into y
  std::vector<float> want = yinit;
  c.ref(want.data(), a.data(), b.data(), n);
  double rel = 0;
  auto expect_all = [&](const float* got, const char* what) {
    for (int64_t i = 0; i < n; ++i)
      if (!close(got[i], want[i], c.tol, &rel)) {
        ADD_FAILURE() << c.name << " " << isa_name(t.isa) << " " << what << " n=" << n << " i=" << i
                      << " x=" << a[i] << " got " << got[i] << " want " << want[i];
        return;
      }
  };
  std::vector<float> y = yinit;
  c.run(t, y.data(), a.data(), b.data(), n);
  expect_all(y.data(), "aligned");
  test::Misaligned ma(a), mb(b), my(yinit);
  c.run(t, my.p, ma.p, mb.p, n);
  expect_all(my.p, "misaligned");
  if (c.in_place) {
    test::Misaligned ip(a);
    c.run(t, ip.p, ip.p, mb.p, n);
    expect_all(ip.p, "in place");
  }
  // Nothing past the end is written.
  EXPECT_EQ(my.p[n], 0.f) << c.name << " wrote past the end at n=" << n;
  return rel;
}

TEST_P(KernelsElementwise, AllEntriesTailsMisalignedInPlace) {
  const auto& t = kernels_for(GetParam());
  uint32_t seed = 1;
  for (const auto& c : cases()) {
    double rel = 0;
    for (int64_t n : test::tail_sizes(GetParam())) rel = std::max(rel, check_case(c, t, n, seed += 3));
    // A long run for the approximations' error statistics.
    rel = std::max(rel, check_case(c, t, 100003, seed += 3));
    if (c.tol.rel > 0) std::cout << "max_rel " << isa_name(GetParam()) << " " << c.name << " " << rel << "\n";
  }
}

TEST_P(KernelsElementwise, SpecialValues) {
  const auto& t = kernels_for(GetParam());
  const float inf = std::numeric_limits<float>::infinity(), nan = std::numeric_limits<float>::quiet_NaN();
  const std::vector<float> x = {0.f,  -0.f, 1.f,   -1.f,   89.f,  -89.f,  -100.f, -104.f, 1e-40f,  inf,
                                -inf, nan,  20.5f, -20.5f, 1e30f, 5e-39f, 3e38f,  0.625f, -0.625f, 0.62f};
  const int64_t n = static_cast<int64_t>(x.size());
  struct U {
    const char* name;
    UnaryFn fn;
    void (*ref)(float*, const float*, int64_t);
    Tol tol;
  };
  const U us[] = {{"exp", t.exp, &ref::exp_ref<float>, {4e-7, 0}},
                  {"log", t.log, &ref::log_ref<float>, {4e-7, 0}},
                  {"sigmoid", t.sigmoid, &ref::sigmoid_ref<float>, {1e-6, 1e-45}},
                  {"tanh", t.tanh, &ref::tanh_ref<float>, {1e-6, 0}},
                  {"mish", t.mish, &ref::mish_ref<float>, {1e-6, 1e-38}},
                  {"relu", t.relu, &ref::relu_ref<float>, {}},
                  {"abs", t.abs, &ref::abs_ref<float>, {}},
                  {"sqrt", t.sqrt, &ref::sqrt_ref<float>, {}}};
  for (const auto& u : us) {
    std::vector<float> got(x.size()), want(x.size());
    u.fn(got.data(), x.data(), n);
    u.ref(want.data(), x.data(), n);
    double rel = 0;
    for (int64_t i = 0; i < n; ++i)
      EXPECT_TRUE(close(got[i], want[i], u.tol, &rel))
          << u.name << "(" << x[i] << ") = " << got[i] << ", want " << want[i];
  }
  // leaky_relu and its backward bit for bit, -0, infinities and NaN included (gy = x).
  {
    std::vector<float> y(x.size()), y_ref(x.size()), gx(x.size()), gx_ref(x.size());
    t.leaky_relu(y.data(), x.data(), 0.2f, n);
    ref::leaky_relu_ref<float>(y_ref.data(), x.data(), 0.2f, n);
    t.leaky_relu_backward(gx.data(), x.data(), x.data(), 0.2f, n);
    ref::leaky_relu_backward_ref<float>(gx_ref.data(), x.data(), x.data(), 0.2f, n);
    double rel = 0;
    for (int64_t i = 0; i < n; ++i) {
      EXPECT_TRUE(close(y[i], y_ref[i], {}, &rel)) << "leaky_relu(" << x[i] << ") = " << y[i];
      EXPECT_TRUE(close(gx[i], gx_ref[i], {}, &rel)) << "leaky_relu_backward(" << x[i] << ") = " << gx[i];
    }
  }
  // NaN propagates through maximum/minimum in either operand.
  const std::vector<float> a = {nan, 1.f, nan, 2.f}, b = {1.f, nan, nan, -0.f};
  std::vector<float> y(4);
  t.maximum(y.data(), a.data(), b.data(), 4);
  EXPECT_TRUE(std::isnan(y[0]) && std::isnan(y[1]) && std::isnan(y[2]));
  EXPECT_EQ(y[3], 2.f);
  t.minimum(y.data(), a.data(), b.data(), 4);
  EXPECT_TRUE(std::isnan(y[0]) && std::isnan(y[1]) && std::isnan(y[2]));
  EXPECT_TRUE(y[3] == 0.f && std::signbit(y[3]));
}

// Every float near exp's overflow (88.72) and through its denormal range down past the underflow to 0
// (-103.97): inf where std::exp overflows, zero where it rounds to zero, the relative tolerance on normal
// results and one denormal step (1.4e-45) absolute below them (so only the last float before either edge may
// round the other way); NaN and the infinities at both ends.
TEST_P(KernelsElementwise, ExpEdgesOfTheRange) {
  const auto& t = kernels_for(GetParam());
  std::vector<float> x;
  for (float f = 88.f; f <= 89.5f; f = std::nextafter(f, 100.f)) x.push_back(f);
  for (float f = -106.f; f <= -86.f; f = std::nextafter(f, 0.f)) x.push_back(f);
  const float inf = std::numeric_limits<float>::infinity();
  for (float f : {inf, -inf, std::numeric_limits<float>::quiet_NaN(), 1e30f, -1e30f}) x.push_back(f);
  std::vector<float> got(x.size()), want(x.size());
  t.exp(got.data(), x.data(), static_cast<int64_t>(x.size()));
  ref::exp_ref<float>(want.data(), x.data(), static_cast<int64_t>(x.size()));
  double rel = 0;
  int64_t bad = 0;
  for (size_t i = 0; i < x.size(); ++i) {
    const float g = got[i], w = want[i];
    bool ok;
    if (std::isinf(g) || std::isinf(w))  // +inf: the finite one, if any, within the tolerance of FLT_MAX
      ok = g == w || std::min(g, w) >= std::numeric_limits<float>::max() * (1 - 4e-7);
    else
      ok = close(g, w, {4e-7, 1.5e-45}, &rel);
    if (!ok && bad++ < 5) ADD_FAILURE() << "exp(" << x[i] << ") = " << got[i] << ", want " << want[i];
  }
  EXPECT_EQ(bad, 0) << "of " << x.size() << " inputs";
}

TEST_P(KernelsElementwise, Reductions) {
  const auto& t = kernels_for(GetParam());
  uint32_t seed = 50;
  auto sizes = test::tail_sizes(GetParam());
  sizes.push_back(1 << 20);
  for (int64_t n : sizes) {
    const auto x = test::random_floats(n, -1, 2, seed++);
    test::Misaligned mx(x);
    double exact = 0, abs_sum = 0;
    for (float v : x) exact += v, abs_sum += std::fabs(v);
    // Blocked float sums: error bound ~ (block + n / block) * eps * sum|x|; 1e-6 * sum|x| covers it.
    EXPECT_NEAR(t.sum(mx.p, n), exact, 1e-6 * abs_sum + 1e-6) << "n=" << n;
    EXPECT_EQ(t.max(mx.p, n), ref::max_ref<float>(x.data(), n)) << "n=" << n;
    EXPECT_EQ(t.min(mx.p, n), ref::min_ref<float>(x.data(), n)) << "n=" << n;
  }
  EXPECT_EQ(t.sum(nullptr, 0), 0.f);
  EXPECT_EQ(t.max(nullptr, 0), -std::numeric_limits<float>::infinity());
  EXPECT_EQ(t.min(nullptr, 0), std::numeric_limits<float>::infinity());
  // A NaN anywhere (including the masked tail) makes max/min NaN.
  for (int64_t n : {int64_t(5), int64_t(37)}) {
    auto x = test::random_floats(n, -1, 1, 9);
    x[n - 1] = std::numeric_limits<float>::quiet_NaN();
    EXPECT_TRUE(std::isnan(t.max(x.data(), n))) << n;
    EXPECT_TRUE(std::isnan(t.min(x.data(), n))) << n;
  }
}

// Summing 2^24 ones exposes naive accumulation (which sticks at 16777216); the blocked sum is exact.
TEST_P(KernelsElementwise, SumIsBlocked) {
  const int64_t n = (int64_t(1) << 24) + 1000;
  std::vector<float> x(static_cast<size_t>(n), 1.f);
  EXPECT_EQ(kernels_for(GetParam()).sum(x.data(), n), static_cast<float>(n));
}

// topk_scan: the same sorted list (distances and columns, ties in column order) as the ref, carried over
// several tiles of one row, for list sizes 1-16 (AVX-512: in registers) and 20 (its scalar fallback), with
// ties, NaN, infinities and the skipped column.
TEST_P(KernelsElementwise, TopkScan) {
  const auto& t = kernels_for(GetParam());
  uint32_t seed = 700;
  for (int64_t want : {1, 2, 5, 15, 16, 20}) {
    for (int64_t n : {7, 16, 100, 515}) {
      auto d = test::random_floats(n, 0, 4, seed++);
      for (auto& v : d) v = std::round(v * 8) / 8;  // many ties
      d[1] = std::numeric_limits<float>::quiet_NaN();
      if (n > 20)
        d[20] = std::numeric_limits<float>::infinity(), d[13] = -std::numeric_limits<float>::infinity();
      const int64_t skip = n / 3;
      std::vector<float> ld(16 + 8, -1.f), rd(ld);
      std::vector<int32_t> lj(ld.size(), -1), rj(ld.size(), -1);
      int64_t cnt = 0, rcnt = 0;
      for (int64_t j0 = 0; j0 < n; j0 += 48) {  // tiles of 48 columns, the list carried across
        const int64_t len = std::min<int64_t>(48, n - j0);
        cnt = t.topk_scan(ld.data(), lj.data(), cnt, want, d.data() + j0, len, j0, skip);
        rcnt = ref::topk_scan_ref<float>(rd.data(), rj.data(), rcnt, want, d.data() + j0, len, j0, skip);
        ASSERT_EQ(cnt, rcnt) << "want=" << want << " n=" << n << " j0=" << j0;
      }
      for (int64_t m = 0; m < cnt; ++m) {
        EXPECT_EQ(lj[m], rj[m]) << "want=" << want << " n=" << n << " m=" << m;
        EXPECT_EQ(ld[m], rd[m]) << "want=" << want << " n=" << n << " m=" << m;
      }
      EXPECT_EQ(ld[static_cast<size_t>(want)], -1.f) << "wrote past the list, want=" << want;  // untouched
    }
  }
}

// softmax_rows / softmax_rows_backward of every ISA against the ref (f64 sums as the truth), over row lengths
// around the vector width (tails), log and plain, with large offsets (the max shift), misaligned pointers,
// and a NaN row that must stay NaN without touching its neighbours.
TEST_P(KernelsElementwise, SoftmaxRows) {
  const auto& t = kernels_for(GetParam());
  uint32_t seed = 900;
  for (int64_t d : {1, 3, 7, 8, 9, 15, 16, 17, 33, 64}) {
    for (bool log : {false, true}) {
      const int64_t rows = 37, n = rows * d;
      auto x = test::random_floats(n, -30, 30, seed++), g = test::random_floats(n, -1, 1, seed++);
      for (int64_t i = 0; i < d; ++i)
        x[static_cast<size_t>(5 * d + i)] += 80.f;  // exp(x) alone would overflow
      x[static_cast<size_t>(9 * d + d / 2)] = std::numeric_limits<float>::quiet_NaN();
      test::Misaligned mx(x), mg(g), my(std::vector<float>(n, 0.f)), mgx(std::vector<float>(n, 0.f));
      t.softmax_rows(my.p, mx.p, rows, d, log);
      std::vector<double> xd(x.begin(), x.end()), yd(n), gd(g.begin(), g.end()), gxd(n);
      ref::softmax_rows_ref<double>(yd.data(), xd.data(), rows, d, log);
      // Backward from the float output, so both sides see the same y.
      std::vector<double> yf(my.p, my.p + n);
      t.softmax_rows_backward(mgx.p, my.p, mg.p, rows, d, log);
      ref::softmax_rows_backward_ref<double>(gxd.data(), yf.data(), gd.data(), rows, d, log);
      for (int64_t i = 0; i < n; ++i) {
        const bool nan_row = i / d == 9;
        if (nan_row) {
          EXPECT_TRUE(std::isnan(my.p[i])) << "d=" << d << " log=" << log << " i=" << i;
          continue;
        }
        EXPECT_NEAR(my.p[i], yd[i], 2e-6 * (log ? std::fabs(yd[i]) + 1 : 1))
            << "d=" << d << " log=" << log << " i=" << i;
        EXPECT_NEAR(mgx.p[i], gxd[i], 1e-5 * (1 + std::fabs(gxd[i])))
            << "backward d=" << d << " log=" << log << " i=" << i;
      }
      EXPECT_EQ(my.p[n], 0.f) << "softmax_rows wrote past the end, d=" << d;
      EXPECT_EQ(mgx.p[n], 0.f) << "softmax_rows_backward wrote past the end, d=" << d;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(AllIsas, KernelsElementwise, ::testing::ValuesIn(test::kAllIsas),
                         [](const auto& info) { return std::string(isa_name(info.param)); });

}  // namespace
}  // namespace kg

// max/min (over a dim and of all elements), argmax/argmin, var, norm: values against naive loops, first-index
// ties, NaN, gradchecks with non-contiguous inputs, the subgradient at 0 of the 2-norm, errors.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>

#include "core/ops.h"
#include "test_util.h"

namespace kg {
namespace {

using test::all_close;
using test::gradcheck_ok;
using test::leaf64;
using Fn = std::function<Tensor(const std::vector<Tensor>&)>;

TEST(OpsReduceExtra, MaxMinOverEachDimMatchNaive) {
  Generator g(1);
  Tensor x = randn({3, 5, 7}, g);
  const std::vector<float> v = x.to_vector<float>();
  for (int64_t dim = 0; dim < 3; ++dim) {
    for (bool is_max : {true, false}) {
      ValuesIndices r = is_max ? max(x, dim, true) : min(x, dim, true);
      Shape ks = x.shape();
      ks[static_cast<size_t>(dim)] = 1;
      ASSERT_EQ(r.values.shape(), ks);
      ASSERT_EQ(r.indices.dtype(), DType::i64);
      const std::vector<float> rv = r.values.to_vector<float>();
      const std::vector<int64_t> ri = r.indices.to_vector<int64_t>();
      int64_t k = 0;
      for (int64_t a = 0; a < ks[0]; ++a)
        for (int64_t b = 0; b < ks[1]; ++b)
          for (int64_t c = 0; c < ks[2]; ++c, ++k) {
            float best = 0;
            int64_t bi = -1;
            for (int64_t i = 0; i < x.size(dim); ++i) {
              const int64_t p[3] = {dim == 0 ? i : a, dim == 1 ? i : b, dim == 2 ? i : c};
              const float e = v[static_cast<size_t>((p[0] * 5 + p[1]) * 7 + p[2])];
              if (bi < 0 || (is_max ? e > best : e < best)) {
                best = e;
                bi = i;
              }
            }
            EXPECT_EQ(rv[static_cast<size_t>(k)], best);
            EXPECT_EQ(ri[static_cast<size_t>(k)], bi);
          }
      ValuesIndices flat = is_max ? max(x, dim) : min(x, dim);
      EXPECT_EQ(flat.values.dim(), 2);
      EXPECT_EQ(flat.values.to_vector<float>(), rv);
    }
  }
  Tensor xt = x.transpose(0, 2);  // strided input gives the same result as its contiguous copy
  EXPECT_TRUE(all_close(max(xt, 1).values, max(xt.contiguous(), 1).values, 0, 0));
  EXPECT_EQ(argmax(xt, 1).to_vector<int64_t>(), max(xt.contiguous(), 1).indices.to_vector<int64_t>());
  EXPECT_EQ(argmin(x, -1).to_vector<int64_t>(), min(x, 2).indices.to_vector<int64_t>());
}

TEST(OpsReduceExtra, TiesGiveFirstIndexAndItsGradient) {
  // Last dim (rows) and a middle dim (column scan) both pick the first of equal values.
  Tensor x = from_vector({1, 3, 3, 2, 5, 5, 5, 0}, {2, 4}).set_requires_grad();
  ValuesIndices r = max(x, 1);
  EXPECT_EQ(r.indices.to_vector<int64_t>(), (std::vector<int64_t>{1, 0}));
  sum(r.values).backward();
  EXPECT_EQ(x.grad().to_vector<float>(), (std::vector<float>{0, 1, 0, 0, 1, 0, 0, 0}));
  Tensor y = from_vector({2, 7, 1, 7, 1, 0}, {3, 2});
  EXPECT_EQ(max(y, 0).indices.to_vector<int64_t>(), (std::vector<int64_t>{0, 0}));
  EXPECT_EQ(min(y, 0).indices.to_vector<int64_t>(), (std::vector<int64_t>{1, 2}));
  Tensor z = from_vector({4, 1, 4, 1}, {4}).set_requires_grad();
  Tensor m = max(z);
  EXPECT_EQ(m.item(), 4.0);
  m.backward();
  EXPECT_EQ(z.grad().to_vector<float>(), (std::vector<float>{1, 0, 0, 0}));
  Tensor w = from_vector({4, 1, 4, 1}, {4}).set_requires_grad();
  min(w).backward();
  EXPECT_EQ(w.grad().to_vector<float>(), (std::vector<float>{0, 1, 0, 0}));
}

TEST(OpsReduceExtra, NanIsTheExtremeAsInPyTorch) {
  Tensor x = from_vector({1.f, NAN, 5.f, NAN}, {4});
  ValuesIndices r = max(x, 0);
  EXPECT_TRUE(std::isnan(r.values.item()));
  EXPECT_EQ(r.indices.item(), 1.0);
  EXPECT_EQ(min(x, 0).indices.item(), 1.0);
  EXPECT_TRUE(std::isnan(max(x).item()));
}

TEST(OpsReduceExtra, MaxOfAllElementsLargeTensorFirstOccurrence) {
  Generator g(2);
  Tensor x = rand({300000}, g, 0.0, 1.0);
  std::vector<float> v = x.to_vector<float>();
  v[123457] = 2.f;  // the same maximum in two different scan blocks: the first one wins
  v[290001] = 2.f;
  v[7] = -1.f;
  v[200000] = -1.f;
  Tensor y = from_vector(v, {300000}).set_requires_grad();
  Tensor m = max(y);
  EXPECT_EQ(m.item(), 2.0);
  m.backward();
  const std::vector<float> gr = y.grad().to_vector<float>();
  EXPECT_EQ(gr[123457], 1.f);
  EXPECT_EQ(gr[290001], 0.f);
  EXPECT_EQ(sum(y.grad()).item(), 1.0);
  EXPECT_EQ(min(y.detach()).item(), -1.0);
  Tensor i = from_vector(std::vector<int64_t>{3, -2, 9, 9}, {2, 2});
  EXPECT_EQ(max(i).item(), 9.0);
  EXPECT_EQ(max(i, 1).indices.to_vector<int64_t>(), (std::vector<int64_t>{0, 0}));
  EXPECT_EQ(max(i, 0).values.to_vector<int64_t>(), (std::vector<int64_t>{9, 9}));
}

TEST(OpsReduceExtra, F32FastPathsMatchGenericPath) {
  // f32 takes SIMD paths (transposed blocks for rows <= 64, column tiles, per-row kernels for long rows); f64
  // takes the plain first-occurrence scan. Integer-valued data makes ties common; some NaNs are planted.
  Generator g(21);
  const struct {
    Shape shape;
    int64_t dim;
  } cases[] = {{{700, 16}, 1}, {{3, 40, 600}, 1}, {{5, 100}, 1}, {{9, 3}, 0}, {{4, 5, 64}, 2}};
  for (const auto& c : cases) {
    std::vector<float> v = rand(c.shape, g, 0.0, 6.0).to_vector<float>();
    for (float& e : v) e = std::floor(e);
    for (size_t i = 0; i < v.size(); i += 97) v[i] = NAN;
    Tensor x = from_vector(v, c.shape);
    for (bool is_max : {true, false}) {
      ValuesIndices f = is_max ? max(x, c.dim) : min(x, c.dim);
      ValuesIndices d = is_max ? max(x.to(DType::f64), c.dim) : min(x.to(DType::f64), c.dim);
      EXPECT_EQ(f.indices.to_vector<int64_t>(), d.indices.to_vector<int64_t>())
          << shape_str(c.shape) << is_max;
      EXPECT_TRUE(all_close(f.values, d.values.to(DType::f32), 0, 0)) << shape_str(c.shape) << is_max;
    }
  }
}

TEST(OpsReduceExtra, MaxMinGradchecks) {
  Tensor x = leaf64({3, 4, 5}, 3);
  const Fn ops[] = {
      [](const std::vector<Tensor>& v) { return max(v[0].transpose(0, 2), 1).values; },
      [](const std::vector<Tensor>& v) { return min(v[0], -1, true).values; },
      [](const std::vector<Tensor>& v) { return max(v[0].slice(1, 1, 4), 0).values; },
      [](const std::vector<Tensor>& v) {
        return max(v[0].permute({2, 0, 1}));
      },
      [](const std::vector<Tensor>& v) { return min(v[0].transpose(1, 2)); },
  };
  for (size_t i = 0; i < std::size(ops); ++i) EXPECT_TRUE(gradcheck_ok(ops[i], {x})) << "op " << i;
}

TEST(OpsReduceExtra, VarMatchesNaive) {
  Generator g(4);
  Tensor x = randn({4, 6, 3}, g, 1.0, 2.0);
  const std::vector<float> v = x.to_vector<float>();
  for (int64_t corr : {0, 1}) {
    // over dim 1
    Tensor r = var(x, {1}, corr);
    ASSERT_EQ(r.shape(), (Shape{4, 3}));
    const std::vector<float> rv = r.to_vector<float>();
    for (int64_t a = 0; a < 4; ++a)
      for (int64_t c = 0; c < 3; ++c) {
        double m = 0, s = 0;
        for (int64_t b = 0; b < 6; ++b) m += v[static_cast<size_t>((a * 6 + b) * 3 + c)];
        m /= 6;
        for (int64_t b = 0; b < 6; ++b) s += std::pow(v[static_cast<size_t>((a * 6 + b) * 3 + c)] - m, 2);
        EXPECT_NEAR(rv[static_cast<size_t>(a * 3 + c)], s / static_cast<double>(6 - corr), 1e-5);
      }
    // over all (empty dims) and over {0, 2} with keepdim
    double m = 0, s = 0;
    for (float e : v) m += e;
    m /= static_cast<double>(v.size());
    for (float e : v) s += (e - m) * (e - m);
    EXPECT_NEAR(var(x, {}, corr).item(), s / static_cast<double>(static_cast<int64_t>(v.size()) - corr),
                1e-5);
    EXPECT_EQ(var(x, {0, 2}, corr, true).shape(), (Shape{1, 6, 1}));
  }
  EXPECT_TRUE(std::isinf(var(from_vector({1.f}, {1}), {0}, 1).item()) ||
              std::isnan(var(from_vector({1.f}, {1}), {0}, 1).item()));  // n - correction = 0, as torch.var
}

TEST(OpsReduceExtra, VarGradchecks) {
  Tensor x = leaf64({3, 4, 5}, 5);
  EXPECT_TRUE(gradcheck_ok([](const std::vector<Tensor>& v) { return var(v[0].transpose(0, 2), {1}); }, {x}));
  EXPECT_TRUE(gradcheck_ok([](const std::vector<Tensor>& v) { return var(v[0], {0, 2}, 0, true); }, {x}));
}

TEST(OpsReduceExtra, NormValuesAndGradchecks) {
  Tensor x = from_vector({3, -4, 0, 1, 2, -2}, {2, 3});
  EXPECT_TRUE(all_close(norm(x, {1}), from_vector({5.f, 3.f}, {2})));
  EXPECT_TRUE(all_close(norm(x, {0}, 1.0, true), from_vector({4.f, 6.f, 2.f}, {1, 3})));
  EXPECT_NEAR(norm(x, {}, 3.0).item(), std::cbrt(27.0 + 64 + 0 + 1 + 8 + 8), 1e-5);
  Tensor a = leaf64({3, 4}, 6);
  for (double p : {2.0, 1.0, 3.0, 0.7}) {
    EXPECT_TRUE(
        gradcheck_ok([p](const std::vector<Tensor>& v) { return norm(v[0].transpose(0, 1), {0}, p); }, {a}))
        << "p " << p;
    EXPECT_TRUE(gradcheck_ok([p](const std::vector<Tensor>& v) { return norm(v[0], {}, p, true); }, {a}))
        << "p " << p;
  }
}

TEST(OpsReduceExtra, NormGradientAtZeroIsZero) {
  Tensor x = from_vector({0, 0, 0, 3, 4, 0}, {2, 3}).set_requires_grad();
  sum(norm(x, {1})).backward();
  EXPECT_EQ(x.grad().to_vector<float>(), (std::vector<float>{0, 0, 0, 0.6f, 0.8f, 0}));
  Tensor y = from_vector({0, 2}, {2}).set_requires_grad();
  sum(norm(y, {0}, 0.5)).backward();  // |x|^(p-1) is infinite at 0 for p < 1: taken as 0 there
  const std::vector<float> gy = y.grad().to_vector<float>();
  EXPECT_EQ(gy[0], 0.f);
  EXPECT_NEAR(gy[1], 1.0, 1e-6);
}

TEST(OpsReduceExtra, Errors) {
  EXPECT_THROW(max(zeros({2, 0}), 1), Error);
  EXPECT_THROW(max(zeros({0})), Error);
  EXPECT_THROW(max(zeros({2, 3}), 2), Error);
  EXPECT_THROW(max(zeros({2}, DType::b8)), Error);
  EXPECT_THROW(var(zeros({2}, DType::i64), {0}), Error);
  EXPECT_THROW(var(zeros({2}), {0}, -1), Error);
  EXPECT_THROW(norm(zeros({2}), {0}, 0.0), Error);
  EXPECT_THROW(norm(zeros({2}), {0}, INFINITY), Error);
  EXPECT_THROW(norm(zeros({2}), {1}), Error);
}

}  // namespace
}  // namespace kg

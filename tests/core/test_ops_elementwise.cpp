// Elementwise ops: values (f32 table path and strided/broadcast path agree), gradchecks in f64 with a
// non-contiguous input, the chosen subgradients at kinks.
#include <gtest/gtest.h>

#include <algorithm>

#include <cmath>

#include "core/ops.h"
#include "test_util.h"

namespace kg {
namespace {

using test::all_close;
using test::gradcheck_ok;
using Fn = std::function<Tensor(const std::vector<Tensor>&)>;

// Inputs in [-1, 1) unless a test asks otherwise.
Tensor leaf64(const Shape& s, uint64_t seed, double lo = -1.0, double hi = 1.0) {
  return test::leaf64(s, seed, lo, hi);
}

TEST(OpsElementwise, BroadcastValues) {
  Tensor a = from_vector({1, 2, 3, 4, 5, 6}, {2, 3});
  Tensor b = from_vector({10, 20, 30}, {3});
  EXPECT_EQ(add(a, b).to_vector<float>(), (std::vector<float>{11, 22, 33, 14, 25, 36}));
  EXPECT_EQ(sub(b, a).to_vector<float>(), (std::vector<float>{9, 18, 27, 6, 15, 24}));
  Tensor c = from_vector({2, 3}, {2, 1});
  EXPECT_EQ(mul(a, c).to_vector<float>(), (std::vector<float>{2, 4, 6, 12, 15, 18}));
  EXPECT_EQ(div(a, 2.0).to_vector<float>(), (std::vector<float>{0.5, 1, 1.5, 2, 2.5, 3}));
  EXPECT_EQ((1.0 - a).to_vector<float>()[0], 0.f);
  EXPECT_THROW(add(a, from_vector({1, 2}, {2})), Error);
  EXPECT_THROW(add(a, a.to(DType::f64)), Error);
}

TEST(OpsElementwise, TablePathMatchesStridedPath) {
  Generator g(5);
  Tensor a = randn({37, 41}, g), b = randn({41, 37}, g);
  Tensor bt = b.transpose(0, 1);  // strided
  Tensor btc = bt.contiguous();   // table path
  EXPECT_TRUE(all_close(add(a, bt), add(a, btc), 0, 0));
  EXPECT_TRUE(all_close(mul(a, bt), mul(a, btc), 0, 0));
  EXPECT_TRUE(all_close(exp(bt), exp(btc), 1e-6, 0));
  EXPECT_TRUE(all_close(maximum(a, bt), maximum(a, btc), 0, 0));
}

// Broadcast f32 rows take the SIMD table (contiguous rows), add_scalar / mul_scalar (a row against one value)
// or the plain loop: every op and both broadcast directions give the per-element result bit for bit.
TEST(OpsElementwise, BroadcastRowsMatchPerElement) {
  Generator g(9);
  const Tensor x = randn({4, 37, 19}, g), col = randn({4, 37, 1}, g), row = randn({1, 1, 19}, g);
  const auto expect_same = [](const Tensor& got, const Tensor& x, const Tensor& y, auto f, const char* what) {
    const Tensor xe = x.expand(got.shape()).contiguous(), ye = y.expand(got.shape()).contiguous();
    const auto gv = got.to_vector<float>(), xv = xe.to_vector<float>(), yv = ye.to_vector<float>();
    for (size_t i = 0; i < gv.size(); ++i) ASSERT_EQ(gv[i], f(xv[i], yv[i])) << what << " at " << i;
  };
  for (const Tensor* y : {&col, &row}) {
    expect_same(
        add(x, *y), x, *y, [](float u, float v) { return u + v; }, "x + y");
    expect_same(
        add(*y, x), *y, x, [](float u, float v) { return u + v; }, "y + x");
    expect_same(
        sub(x, *y), x, *y, [](float u, float v) { return u - v; }, "x - y");
    expect_same(
        sub(*y, x), *y, x, [](float u, float v) { return u - v; }, "y - x");
    expect_same(
        mul(x, *y), x, *y, [](float u, float v) { return u * v; }, "x * y");
    expect_same(
        mul(*y, x), *y, x, [](float u, float v) { return u * v; }, "y * x");
    expect_same(
        div(x, *y), x, *y, [](float u, float v) { return u / v; }, "x / y");
    expect_same(
        div(*y, x), *y, x, [](float u, float v) { return u / v; }, "y / x");
    expect_same(
        maximum(x, *y), x, *y, [](float u, float v) { return std::max(u, v); }, "max");
  }
}

TEST(OpsElementwise, BinaryGradchecks) {
  Tensor a = leaf64({3, 4}, 1), b = leaf64({4, 3}, 2, 0.5, 2.0), c = leaf64({4}, 3, 0.5, 2.0);
  const Fn ops[] = {
      [](const std::vector<Tensor>& v) { return add(v[0], v[1].transpose(0, 1)); },
      [](const std::vector<Tensor>& v) { return sub(v[0], v[2]); },
      [](const std::vector<Tensor>& v) { return mul(v[0], v[1].transpose(0, 1)); },
      [](const std::vector<Tensor>& v) { return div(v[0], v[1].transpose(0, 1)); },
      [](const std::vector<Tensor>& v) { return div(v[2], v[0]); },
      [](const std::vector<Tensor>& v) { return maximum(v[0], v[1].transpose(0, 1)); },
      [](const std::vector<Tensor>& v) { return minimum(v[0], v[2]); },
      [](const std::vector<Tensor>& v) { return where(gt(v[0], 0.0), v[0], v[2]); },
  };
  for (size_t i = 0; i < std::size(ops); ++i) EXPECT_TRUE(gradcheck_ok(ops[i], {a, b, c})) << "op " << i;
}

TEST(OpsElementwise, UnaryGradchecks) {
  Tensor x = leaf64({3, 5}, 4, 0.2, 2.0);  // positive: log, sqrt, pow defined
  Tensor s = leaf64({5, 3}, 5, -2.0, 2.0);
  const Fn ops[] = {
      [](const std::vector<Tensor>& v) { return exp(v[1].transpose(0, 1)); },
      [](const std::vector<Tensor>& v) { return log(v[0]); },
      [](const std::vector<Tensor>& v) { return sqrt(v[0].slice(1, 1, 4)); },
      [](const std::vector<Tensor>& v) { return abs(v[1]); },
      [](const std::vector<Tensor>& v) { return pow(v[0], 2.5); },
      [](const std::vector<Tensor>& v) { return square(v[1].transpose(0, 1)); },
      [](const std::vector<Tensor>& v) { return clamp(v[1], -0.7, 0.9); },
      [](const std::vector<Tensor>& v) { return neg(add(mul(v[1], 3.0), 1.0)); },
      [](const std::vector<Tensor>& v) { return div(v[0], 3.0); },
  };
  for (size_t i = 0; i < std::size(ops); ++i) EXPECT_TRUE(gradcheck_ok(ops[i], {x, s})) << "op " << i;
}

TEST(OpsElementwise, SubgradientsAtKinks) {
  Tensor x = from_vector({0.f, 1.f, -1.f}, {3}).set_requires_grad();
  sum(abs(x)).backward();
  EXPECT_EQ(x.grad().to_vector<float>(), (std::vector<float>{0, 1, -1}));
  Tensor y = from_vector({1.f, 2.f}, {2}).set_requires_grad();
  sum(clamp(y, 1.0, 1.5)).backward();  // boundary included, beyond excluded
  EXPECT_EQ(y.grad().to_vector<float>(), (std::vector<float>{1, 0}));
  Tensor a = from_vector({1.f}, {1}).set_requires_grad(), b = from_vector({1.f}, {1}).set_requires_grad();
  sum(maximum(a, b)).backward();  // tie: the gradient goes to the first operand
  EXPECT_EQ(a.grad().item(), 1.0);
  EXPECT_EQ(b.grad().item(), 0.0);
}

TEST(OpsElementwise, ComparisonsAndInPlace) {
  Tensor a = from_vector({1, 5, 3}, {3}), b = from_vector({2, 5, 1}, {3});
  EXPECT_EQ(gt(a, b).to_vector<uint8_t>(), (std::vector<uint8_t>{0, 0, 1}));
  EXPECT_EQ(eq(a, b).to_vector<uint8_t>(), (std::vector<uint8_t>{0, 1, 0}));
  EXPECT_EQ(logical_not(ge(a, b)).to_vector<uint8_t>(), (std::vector<uint8_t>{1, 0, 0}));
  Tensor nan = from_vector({1.f, NAN, INFINITY}, {3});
  EXPECT_EQ(isfinite(nan).to_vector<uint8_t>(), (std::vector<uint8_t>{1, 0, 0}));
  Tensor c = a.clone();
  add_(c, b);
  EXPECT_EQ(c.to_vector<float>(), (std::vector<float>{3, 10, 4}));
  add_scaled_(c, b, -1.0);
  EXPECT_EQ(c.to_vector<float>(), a.to_vector<float>());
  mul_(c, 2.0);
  EXPECT_EQ(c.to_vector<float>(), (std::vector<float>{2, 10, 6}));
  fill_(c.slice(0, 1, 3), 7.0);
  EXPECT_EQ(c.to_vector<float>(), (std::vector<float>{2, 7, 7}));
  copy_(c, from_vector({9.f}, {1}));
  EXPECT_EQ(c.to_vector<float>(), (std::vector<float>{9, 9, 9}));
}

}  // namespace
}  // namespace kg

// Activations: values against naive double loops (f32 table path and f64 path, contiguous and strided),
// gradchecks in f64 with non-contiguous inputs, the subgradients at kinks, softmax stability, errors.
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

/// Applies f to every element of x (computed in double) -> f64 tensor of x's shape.
Tensor naive_map(const Tensor& x, const std::function<double(double)>& f) {
  std::vector<double> v = x.to_vector<double>();
  for (double& e : v) e = f(e);
  return from_vector(v, x.shape());
}

double naive_softplus(double v) { return std::log1p(std::exp(v)); }

TEST(OpsActivation, ElementwiseValuesMatchNaiveLoops) {
  Generator g(3);
  Tensor x = randn({33, 47}, g, 0.0, 3.0);                   // 1551 elements: SIMD body and tails
  Tensor xt = randn({47, 33}, g, 0.0, 3.0).transpose(0, 1);  // strided input
  const struct {
    std::function<Tensor(const Tensor&)> op;
    std::function<double(double)> ref;
    const char* name;
  } cases[] = {
      {[](const Tensor& t) { return relu(t); }, [](double v) { return v > 0 ? v : 0.0; }, "relu"},
      {[](const Tensor& t) { return leaky_relu(t, 0.1); }, [](double v) { return v > 0 ? v : 0.1 * v; },
       "leaky_relu"},
      {[](const Tensor& t) { return sigmoid(t); }, [](double v) { return 1.0 / (1.0 + std::exp(-v)); },
       "sigmoid"},
      {[](const Tensor& t) { return tanh(t); }, [](double v) { return std::tanh(v); }, "tanh"},
      {[](const Tensor& t) { return mish(t); }, [](double v) { return v * std::tanh(naive_softplus(v)); },
       "mish"},
      {[](const Tensor& t) { return softplus(t); }, naive_softplus, "softplus"},
  };
  for (const auto& c : cases) {
    for (const Tensor& in : {x, xt}) {
      EXPECT_TRUE(all_close(c.op(in), naive_map(in, c.ref).to(DType::f32), 1e-5, 1e-6)) << c.name;
      Tensor in64 = in.to(DType::f64);
      EXPECT_TRUE(all_close(c.op(in64), naive_map(in64, c.ref), 1e-12, 1e-14)) << c.name << " f64";
    }
  }
}

TEST(OpsActivation, SoftplusBetaAndThreshold) {
  Tensor x = from_vector({-3.f, 0.f, 5.f, 30.f}, {4});
  const std::vector<float> y = softplus(x, 2.0, 20.0).to_vector<float>();
  EXPECT_NEAR(y[0], std::log1p(std::exp(-6.0)) / 2.0, 1e-7);
  EXPECT_NEAR(y[1], std::log(2.0) / 2.0, 1e-7);
  EXPECT_NEAR(y[2], std::log1p(std::exp(10.0)) / 2.0, 1e-6);
  EXPECT_EQ(y[3], 30.f);  // beta * x = 60 > threshold: linear
  EXPECT_THROW(softplus(x, 0.0), Error);
}

TEST(OpsActivation, ElementwiseGradchecks) {
  Tensor a = leaf64({4, 5}, 1), b = leaf64({5, 4}, 2);
  const Fn ops[] = {
      [](const std::vector<Tensor>& v) { return relu(v[1].transpose(0, 1)); },
      [](const std::vector<Tensor>& v) { return leaky_relu(v[1].transpose(0, 1), 0.2); },
      [](const std::vector<Tensor>& v) { return sigmoid(v[1].transpose(0, 1)); },
      [](const std::vector<Tensor>& v) { return tanh(v[0].slice(1, 1, 5)); },
      [](const std::vector<Tensor>& v) { return mish(v[1].transpose(0, 1)); },
      [](const std::vector<Tensor>& v) { return softplus(v[1].transpose(0, 1), 1.5, 2.0); },
      [](const std::vector<Tensor>& v) { return mish(v[0]) * relu(v[1].transpose(0, 1)); },
  };
  for (size_t i = 0; i < std::size(ops); ++i) EXPECT_TRUE(gradcheck_ok(ops[i], {a, b})) << "op " << i;
}

TEST(OpsActivation, F32BackwardMatchesF64) {
  Generator g(8);
  Tensor x64 = randn({3, 700}, g, 0.0, 3.0, DType::f64);
  const std::function<Tensor(const Tensor&)> ops[] = {
      [](const Tensor& t) { return relu(t); },       [](const Tensor& t) { return sigmoid(t); },
      [](const Tensor& t) { return tanh(t); },       [](const Tensor& t) { return mish(t); },
      [](const Tensor& t) { return softmax(t, 1); }, [](const Tensor& t) { return log_softmax(t, 0); },
  };
  Tensor w = randn({3, 700}, g, 0.0, 1.0, DType::f64);
  for (size_t i = 0; i < std::size(ops); ++i) {
    Tensor a = x64.clone().set_requires_grad(), b = x64.to(DType::f32).set_requires_grad();
    sum(ops[i](a) * w).backward();
    sum(ops[i](b) * w.to(DType::f32)).backward();
    EXPECT_TRUE(all_close(b.grad(), a.grad().to(DType::f32), 1e-4, 1e-5)) << "op " << i;
  }
}

TEST(OpsActivation, SubgradientsAtKinks) {
  Tensor x = from_vector({-1.f, 0.f, 2.f}, {3}).set_requires_grad();
  sum(relu(x)).backward();
  EXPECT_EQ(x.grad().to_vector<float>(), (std::vector<float>{0, 0, 1}));  // relu'(0) = 0
  Tensor y = from_vector({-1.f, 0.f, 2.f}, {3}).set_requires_grad();
  sum(leaky_relu(y, 0.25)).backward();
  EXPECT_EQ(y.grad().to_vector<float>(), (std::vector<float>{0.25f, 0.25f, 1}));  // slope at 0
  Tensor z = from_vector({-1.f, 0.f, 2.f}, {3}).set_requires_grad();
  Tensor w = from_vector({0.5f}, {1}).set_requires_grad();
  sum(prelu(z, w)).backward();
  EXPECT_EQ(z.grad().to_vector<float>(), (std::vector<float>{0.5f, 0.5f, 1}));
  EXPECT_EQ(w.grad().to_vector<float>(), (std::vector<float>{-1.f}));  // x = 0 contributes 0
  Tensor n = from_vector({NAN}, {1});
  EXPECT_TRUE(std::isnan(relu(n).item()));
}

TEST(OpsActivation, PreluValuesPerChannelAndShared) {
  Tensor x = from_vector({-1, 2, -3, 4, -5, 6, -7, 8}, {2, 2, 2});  // (B=2, C=2, 2)
  Tensor w = from_vector({0.5f, 0.25f}, {2});
  EXPECT_EQ(prelu(x, w).to_vector<float>(), (std::vector<float>{-0.5, 2, -0.75, 4, -2.5, 6, -1.75, 8}));
  Tensor s = from_vector({0.1f}, {1});
  EXPECT_TRUE(all_close(prelu(x, s), from_vector({-0.1f, 2, -0.3f, 4, -0.5f, 6, -0.7f, 8}, {2, 2, 2})));
  EXPECT_TRUE(
      all_close(prelu(from_vector({-2.f, 3.f}, {2}), s), from_vector({-0.2f, 3.f}, {2})));  // 1-D, shared
  EXPECT_THROW(prelu(x, from_vector({1.f, 2.f, 3.f}, {3})), Error);
  EXPECT_THROW(prelu(from_vector({1.f, 2.f}, {2}), w), Error);  // no channel dim
  EXPECT_THROW(prelu(x, w.to(DType::f64)), Error);
}

TEST(OpsActivation, PreluGradcheck) {
  Tensor x = leaf64({3, 2, 4}, 4), w = leaf64({4}, 5, 0.1, 0.9), ws = leaf64({1}, 6, 0.1, 0.9);
  EXPECT_TRUE(gradcheck_ok(
      [](const std::vector<Tensor>& v) {
        return prelu(v[0].permute({1, 2, 0}), v[1]);
      },
      {x, w}));
  EXPECT_TRUE(gradcheck_ok([](const std::vector<Tensor>& v) { return prelu(v[0].transpose(0, 2), v[2]); },
                           {x, w, ws}));
}

TEST(OpsActivation, PreluF32LargeSharedWeightGrad) {
  // The weight gradient is a blocked parallel sum: check it against a double loop on a big tensor.
  Generator g(9);
  Tensor x = randn({2, 8, 100, 70}, g).set_requires_grad();
  Tensor w = from_vector({0.2f}, {1}).set_requires_grad();
  sum(prelu(x, w)).backward();
  double ref = 0;
  for (float v : x.to_vector<float>())
    if (!(v > 0)) ref += v;
  EXPECT_NEAR(w.grad().item(), ref, 1e-6 * std::fabs(ref) + 1e-3);
}

/// softmax over dim by naive double loops.
Tensor naive_softmax(const Tensor& x, int64_t dim, bool log) {
  Tensor xc = x.to(DType::f64).contiguous();
  const std::vector<double> v = xc.to_vector<double>();
  std::vector<double> out(v.size());
  int64_t outer = 1, inner = 1;
  for (int64_t d = 0; d < dim; ++d) outer *= x.size(d);
  for (int64_t d = dim + 1; d < x.dim(); ++d) inner *= x.size(d);
  const int64_t D = x.size(dim);
  for (int64_t o = 0; o < outer; ++o)
    for (int64_t j = 0; j < inner; ++j) {
      double m = -INFINITY, s = 0;
      for (int64_t d = 0; d < D; ++d) m = std::max(m, v[static_cast<size_t>((o * D + d) * inner + j)]);
      for (int64_t d = 0; d < D; ++d) s += std::exp(v[static_cast<size_t>((o * D + d) * inner + j)] - m);
      for (int64_t d = 0; d < D; ++d) {
        const size_t k = static_cast<size_t>((o * D + d) * inner + j);
        out[k] = log ? v[k] - m - std::log(s) : std::exp(v[k] - m) / s;
      }
    }
  return from_vector(out, x.shape());
}

TEST(OpsActivation, SoftmaxValuesEveryLayout) {
  Generator g(11);
  Tensor x = randn({3, 5, 300}, g, 0.0, 4.0);  // inner 300 > one column chunk (256): chunk tail covered
  for (int64_t dim = 0; dim < 3; ++dim) {
    for (bool log : {false, true}) {
      Tensor y = log ? log_softmax(x, dim) : softmax(x, dim);
      EXPECT_TRUE(all_close(y, naive_softmax(x, dim, log).to(DType::f32), 1e-5, 1e-6)) << dim << log;
      Tensor x64 = x.to(DType::f64);
      Tensor y64 = log ? log_softmax(x64, dim) : softmax(x64, dim);
      EXPECT_TRUE(all_close(y64, naive_softmax(x64, dim, log), 1e-12, 1e-14)) << dim << log;
    }
  }
  Tensor xt = x.transpose(0, 2);  // strided input
  EXPECT_TRUE(all_close(softmax(xt, 1), naive_softmax(xt, 1, false).to(DType::f32), 1e-5, 1e-6));
  EXPECT_TRUE(all_close(softmax(x, -1), softmax(x, 2), 0, 0));
}

TEST(OpsActivation, SoftmaxShortRowBlocksAndLongRows) {
  // Rows of <= 64 go through transposed blocks of 4096 elements (several blocks plus a partial one here),
  // longer rows through per-row kernels; both against naive loops, forward and backward (f32 against f64).
  Generator g(13);
  for (const Shape& s : {Shape{1000, 16}, Shape{300, 64}, Shape{50, 65}, Shape{17, 1}, Shape{2, 3, 7, 16}}) {
    Tensor x = randn(s, g, 0.0, 3.0);
    Tensor w = randn(s, g, 0.0, 1.0, DType::f64);
    for (bool log : {false, true}) {
      const int64_t last = static_cast<int64_t>(s.size()) - 1;
      Tensor y = log ? log_softmax(x, -1) : softmax(x, -1);
      EXPECT_TRUE(all_close(y, naive_softmax(x, last, log).to(DType::f32), 1e-5, 1e-6))
          << shape_str(s) << log;
      Tensor a = x.to(DType::f64).set_requires_grad(), b = x.clone().set_requires_grad();
      sum((log ? log_softmax(a, -1) : softmax(a, -1)) * w).backward();
      sum((log ? log_softmax(b, -1) : softmax(b, -1)) * w.to(DType::f32)).backward();
      EXPECT_TRUE(all_close(b.grad(), a.grad().to(DType::f32), 1e-4, 1e-5)) << shape_str(s) << log;
    }
  }
}

TEST(OpsActivation, SoftmaxIsNumericallyStable) {
  Tensor x = from_vector({1000.f, 1001.f, -1000.f, 0.f, 0.f, 0.f}, {2, 3});
  const std::vector<float> y = softmax(x, 1).to_vector<float>();
  const double e = std::exp(-1.0);
  EXPECT_NEAR(y[0], e / (1 + e), 1e-6);
  EXPECT_NEAR(y[1], 1 / (1 + e), 1e-6);
  EXPECT_EQ(y[2], 0.f);
  EXPECT_NEAR(y[3], 1.0 / 3, 1e-7);
  const std::vector<float> ly = log_softmax(x, 1).to_vector<float>();
  EXPECT_NEAR(ly[1], -std::log1p(e), 1e-6);
  EXPECT_NEAR(ly[2], -2001.0 - std::log1p(e), 1e-3);  // finite, not -inf
  EXPECT_TRUE(std::isfinite(ly[2]));
  // Masked entries (-inf) get probability 0 and a finite gradient elsewhere.
  Tensor m = from_vector({-INFINITY, 0.f, 0.f}, {1, 3}).set_requires_grad();
  Tensor pm = softmax(m, 1);
  EXPECT_EQ(pm.to_vector<float>(), (std::vector<float>{0.f, 0.5f, 0.5f}));
  sum(pm * from_vector({1.f, 2.f, 3.f}, {1, 3})).backward();
  const std::vector<float> gm = m.grad().to_vector<float>();
  EXPECT_EQ(gm[0], 0.f);
  EXPECT_NEAR(gm[1], -0.25, 1e-6);
  EXPECT_NEAR(gm[2], 0.25, 1e-6);
}

TEST(OpsActivation, SoftmaxGradchecks) {
  Tensor x = leaf64({3, 4, 5}, 12);
  const Fn ops[] = {
      [](const std::vector<Tensor>& v) { return softmax(v[0].transpose(0, 2), -1); },
      [](const std::vector<Tensor>& v) { return softmax(v[0], 1); },
      [](const std::vector<Tensor>& v) { return softmax(v[0].slice(2, 1, 4), 0); },
      [](const std::vector<Tensor>& v) { return log_softmax(v[0].transpose(1, 2), 2); },
      [](const std::vector<Tensor>& v) { return log_softmax(v[0], 1); },
      [](const std::vector<Tensor>& v) {
        return log_softmax(v[0].permute({2, 0, 1}), 0);
      },
  };
  for (size_t i = 0; i < std::size(ops); ++i) EXPECT_TRUE(gradcheck_ok(ops[i], {x})) << "op " << i;
}

TEST(OpsActivation, Errors) {
  Tensor i = zeros({2, 3}, DType::i64);
  EXPECT_THROW(relu(i), Error);
  EXPECT_THROW(mish(i), Error);
  EXPECT_THROW(softmax(i, 0), Error);
  EXPECT_THROW(leaky_relu(i), Error);
  Tensor x = zeros({2, 3});
  EXPECT_THROW(softmax(x, 2), Error);
  EXPECT_THROW(log_softmax(x, -3), Error);
  try {
    softmax(x, 5);
    FAIL() << "no throw";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("softmax"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace kg

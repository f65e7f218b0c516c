// batch_norm / layer_norm: values against naive per-channel statistics, running-stat updates (unbiased
// variance, momentum), eval mode, f32 gradients against f64, gradchecks in f64 with non-contiguous input, errors.
#include <gtest/gtest.h>

#include <cmath>

#include "core/ops.h"
#include "test_util.h"

namespace kg {
namespace {

using test::all_close;
using test::gradcheck_ok;
using V = const std::vector<Tensor>&;

Tensor leaf64(const Shape& s, uint64_t seed, double mean = 0.0) {
  Generator g(seed);
  return randn(s, g, mean, 1.0, DType::f64).set_requires_grad();
}

/// Naive per-channel mean and biased variance of x (B, C, ...).
void channel_stats(const Tensor& x, std::vector<double>* m, std::vector<double>* v) {
  const int64_t B = x.size(0), C = x.size(1), S = x.numel() / (B * C);
  const std::vector<double> d = x.contiguous().to_vector<double>();
  m->assign(C, 0.0);
  v->assign(C, 0.0);
  for (int64_t c = 0; c < C; ++c) {
    for (int64_t b = 0; b < B; ++b)
      for (int64_t s = 0; s < S; ++s) (*m)[c] += d[(b * C + c) * S + s];
    (*m)[c] /= static_cast<double>(B * S);
    for (int64_t b = 0; b < B; ++b)
      for (int64_t s = 0; s < S; ++s) (*v)[c] += std::pow(d[(b * C + c) * S + s] - (*m)[c], 2);
    (*v)[c] /= static_cast<double>(B * S);
  }
}

TEST(OpsNorm, BatchNormTrainValuesAndRunningStats) {
  Generator g(1);
  for (const Shape& shape : {Shape{6, 3}, Shape{2, 3, 50}, Shape{2, 3, 7, 5}, Shape{2, 3, 40, 20}}) {
    Tensor x = randn(shape, g, 5.0, 2.0);  // a large mean: the shifted one-pass variance must not cancel
    Tensor w = randn({3}, g), b = randn({3}, g);
    Tensor rm = from_vector({0.5f, -1.f, 2.f}, {3}), rv = from_vector({1.f, 2.f, 0.5f}, {3});
    Tensor y = batch_norm(x, w, b, rm, rv, /*training=*/true, 0.1, 1e-5);
    std::vector<double> m, v;
    channel_stats(x, &m, &v);
    const int64_t C = 3, S = x.numel() / (shape[0] * C), n = shape[0] * S;
    std::vector<double> expect(static_cast<size_t>(x.numel()));
    const std::vector<double> xd = x.to_vector<double>(), wd = w.to_vector<double>(), bd = b.to_vector<double>();
    for (int64_t i = 0; i < x.numel(); ++i) {
      const int64_t c = (i / S) % C;
      expect[i] = (xd[i] - m[c]) / std::sqrt(v[c] + 1e-5) * wd[c] + bd[c];
    }
    EXPECT_TRUE(all_close(y, from_vector(expect, shape), 1e-4, 1e-5)) << shape_str(shape);
    const std::vector<double> rm0 = {0.5, -1, 2}, rv0 = {1, 2, 0.5};
    for (int64_t c = 0; c < C; ++c) {
      EXPECT_NEAR(rm.to_vector<double>()[c], 0.9 * rm0[c] + 0.1 * m[c], 1e-5);
      EXPECT_NEAR(rv.to_vector<double>()[c], 0.9 * rv0[c] + 0.1 * v[c] * n / (n - 1.0), 1e-5);  // unbiased
    }
  }
}

TEST(OpsNorm, BatchNormEvalUsesRunningStats) {
  Generator g(2);
  Tensor x = randn({2, 2, 3, 3}, g);
  Tensor rm = from_vector({1.f, -2.f}, {2}), rv = from_vector({4.f, 0.25f}, {2});
  Tensor y = batch_norm(x, Tensor(), Tensor(), rm, rv, /*training=*/false);
  const std::vector<float> xd = x.to_vector<float>(), yd = y.to_vector<float>();
  for (size_t i = 0; i < xd.size(); ++i) {
    const size_t c = (i / 9) % 2;
    const float m = c == 0 ? 1.f : -2.f, var = c == 0 ? 4.f : 0.25f;
    EXPECT_NEAR(yd[i], (xd[i] - m) / std::sqrt(var + 1e-5f), 1e-5);
  }
  EXPECT_EQ(rm.to_vector<float>(), (std::vector<float>{1.f, -2.f}));  // untouched
  // No running stats: batch statistics even in eval, as torch.
  Tensor z = batch_norm(x, Tensor(), Tensor(), Tensor(), Tensor(), false);
  EXPECT_NEAR(mean(z.select(1, 0)).item(), 0.0, 1e-5);
}

TEST(OpsNorm, BatchNormGradchecks) {
  Tensor x = leaf64({3, 2, 4}, 1, 3.0), w = leaf64({2}, 2), b = leaf64({2}, 3);
  Tensor rm = zeros({2}, DType::f64), rv = ones({2}, DType::f64);
  // x (3, 2, 4) viewed as a non-contiguous (4, 2, 3): batch dims 4, channels 2, points 3.
  EXPECT_TRUE(gradcheck_ok([](V t) { return batch_norm(t[0].transpose(0, 2), t[1], t[2], Tensor(), Tensor(), true); },
                           {x, w, b}));
  EXPECT_TRUE(gradcheck_ok([&](V t) { return batch_norm(t[0].transpose(0, 2), t[1], t[2], rm, rv, false); },
                           {x, w, b}));
  EXPECT_TRUE(gradcheck_ok(
      [](V t) { return batch_norm(t[0].transpose(0, 2), Tensor(), Tensor(), Tensor(), Tensor(), true); },
                           {x}));
  // Rows of >= 512 values take the channel-by-channel path.
  Tensor xl = leaf64({1, 2, 520}, 6, -2.0);
  EXPECT_TRUE(gradcheck_ok([](V t) { return batch_norm(t[0], t[1], Tensor(), Tensor(), Tensor(), true); },
                           {xl, leaf64({2}, 7)}));
  Tensor x2 = leaf64({5, 3}, 4);
  EXPECT_TRUE(gradcheck_ok([](V t) { return batch_norm(t[0], Tensor(), t[1], Tensor(), Tensor(), true); },
                           {x2, leaf64({3}, 5)}));
}

TEST(OpsNorm, BatchNormFloat32GradsMatchFloat64) {
  Generator g(3);
  // Long rows (kernel-table chunks, channel by channel), short rows and (B, C) (batch-major plain loops).
  for (const Shape& shape : {Shape{2, 4, 33, 70}, Shape{40, 4, 9}, Shape{300, 4}}) {
    Tensor x64 = randn(shape, g, 1.0, 2.0, DType::f64), w64 = randn({4}, g, 0, 1, DType::f64);
    Tensor gy64 = randn(x64.shape(), g, 0, 1, DType::f64);
    std::vector<Tensor> grads[2];
    for (int k = 0; k < 2; ++k) {
      const DType dt = k == 0 ? DType::f32 : DType::f64;
      Tensor x = x64.to(dt).set_requires_grad(), w = w64.to(dt).set_requires_grad();
      Tensor b = zeros({4}, dt).set_requires_grad();
      batch_norm(x, w, b, Tensor(), Tensor(), true).backward(gy64.to(dt));
      grads[k] = {x.grad(), w.grad(), b.grad()};
    }
    for (size_t i = 0; i < 3; ++i)
      EXPECT_TRUE(all_close(grads[0][i], grads[1][i], 1e-3, 1e-4)) << shape_str(shape) << " input " << i;
  }
}

// Data whose mean is large against its spread (here 4000 vs 1): computing y = a x + c or dx = k1 gy + k2 x + k3
// directly cancels two terms of size ~|mean| / std and loses ~eps * 4000 relative accuracy (about 5e-4);
// centring on the rounded mean and correcting in double keeps f32 within a few ulps of f64.
TEST(OpsNorm, BatchNormFloat32AccurateForLargeMeans) {
  Generator g(5);
  for (const Shape& shape : {Shape{2, 3, 40, 50}, Shape{64, 3}}) {
    // Inputs rounded to f32 first, so both precisions see the same values.
    Tensor x64 = randn(shape, g, 4000.0, 1.0, DType::f32).to(DType::f64);
    Tensor w64 = randn({3}, g, 1.0, 0.2, DType::f64), b64 = randn({3}, g, 0.0, 1.0, DType::f64);
    Tensor gy64 = randn(x64.shape(), g, 0.0, 1.0, DType::f32).to(DType::f64);
    std::vector<Tensor> out[2];
    for (int k = 0; k < 2; ++k) {
      const DType dt = k == 0 ? DType::f32 : DType::f64;
      Tensor x = x64.to(dt).set_requires_grad(), w = w64.to(dt).set_requires_grad();
      Tensor b = b64.to(dt).set_requires_grad();
      Tensor y = batch_norm(x, w, b, Tensor(), Tensor(), true);
      y.backward(gy64.to(dt));
      out[k] = {y.detach(), x.grad(), w.grad(), b.grad()};
    }
    for (size_t i = 0; i < 4; ++i) {
      const Tensor diff = abs(sub(out[0][i].to(DType::f64), out[1][i]));
      const double scale = max(abs(out[1][i])).item<double>();
      EXPECT_LE(max(diff).item<double>(), 1e-5 * scale) << shape_str(shape) << " output " << i;
    }
  }
}

TEST(OpsNorm, BatchNormErrors) {
  Tensor x = ones({2, 3, 4});
  EXPECT_THROW(batch_norm(ones({3}), Tensor(), Tensor(), Tensor(), Tensor(), true), Error);
  EXPECT_THROW(batch_norm(x, ones({4}), Tensor(), Tensor(), Tensor(), true), Error);
  EXPECT_THROW(batch_norm(x, Tensor(), Tensor(), ones({3}), Tensor(), true), Error);
  EXPECT_THROW(batch_norm(x, ones({3}, DType::f64), Tensor(), Tensor(), Tensor(), true), Error);
  EXPECT_THROW(batch_norm(ones({1, 3}), Tensor(), Tensor(), Tensor(), Tensor(), true), Error);  // 1 value/channel
  EXPECT_NO_THROW(batch_norm(ones({1, 3}), Tensor(), Tensor(), zeros({3}), ones({3}), false));
  Tensor rm = zeros({3}).set_requires_grad();
  EXPECT_THROW(batch_norm(x, Tensor(), Tensor(), rm, ones({3}), true), Error);
}

TEST(OpsNorm, LayerNorm) {
  Generator g(4);
  Tensor x = randn({3, 4, 5}, g), w = randn({4, 5}, g), b = randn({4, 5}, g);
  Tensor y = layer_norm(x, 2, w, b);
  for (int64_t r = 0; r < 3; ++r) {
    Tensor xr = x.select(0, r);
    const double m = mean(xr).item(), v = mean(square(sub(xr, m))).item();
    Tensor expect = add(mul(div(sub(xr, m), std::sqrt(v + 1e-5)), w), b);
    EXPECT_TRUE(all_close(y.select(0, r), expect, 1e-4, 1e-5));
  }
  Tensor x64 = leaf64({4, 3, 2}, 6), w64 = leaf64({4}, 7), b64 = leaf64({4}, 8);
  EXPECT_TRUE(gradcheck_ok([](V t) { return layer_norm(t[0].transpose(0, 2), 1, t[1], t[2]); }, {x64, w64, b64}));
  EXPECT_TRUE(gradcheck_ok([](V t) { return layer_norm(t[0].transpose(1, 2), 2, Tensor(), Tensor()); }, {x64}));
  EXPECT_THROW(layer_norm(x, 0, Tensor(), Tensor()), Error);
  EXPECT_THROW(layer_norm(x, 1, ones({4}), Tensor()), Error);
}

}  // namespace
}  // namespace kg

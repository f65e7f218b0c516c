// batch_norm / layer_norm: values against naive per-channel statistics, running-stat updates (unbiased
// variance, momentum), eval mode, f32 gradients against f64, gradchecks in f64 with non-contiguous input,
// errors.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>

#include "core/ops.h"
#include "test_util.h"

namespace kg {
namespace {

using test::all_close;
using test::gradcheck_ok;
using test::normal_leaf64;
using V = const std::vector<Tensor>&;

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
    const std::vector<double> xd = x.to_vector<double>(), wd = w.to_vector<double>(),
                              bd = b.to_vector<double>();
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
  Tensor x = normal_leaf64({3, 2, 4}, 1, 3.0), w = normal_leaf64({2}, 2), b = normal_leaf64({2}, 3);
  Tensor rm = zeros({2}, DType::f64), rv = ones({2}, DType::f64);
  // x (3, 2, 4) viewed as a non-contiguous (4, 2, 3): batch dims 4, channels 2, points 3.
  EXPECT_TRUE(gradcheck_ok(
      [](V t) { return batch_norm(t[0].transpose(0, 2), t[1], t[2], Tensor(), Tensor(), true); }, {x, w, b}));
  EXPECT_TRUE(gradcheck_ok([&](V t) { return batch_norm(t[0].transpose(0, 2), t[1], t[2], rm, rv, false); },
                           {x, w, b}));
  EXPECT_TRUE(gradcheck_ok(
      [](V t) { return batch_norm(t[0].transpose(0, 2), Tensor(), Tensor(), Tensor(), Tensor(), true); },
      {x}));
  // Rows of >= 512 values take the channel-by-channel path.
  Tensor xl = normal_leaf64({1, 2, 520}, 6, -2.0);
  EXPECT_TRUE(gradcheck_ok([](V t) { return batch_norm(t[0], t[1], Tensor(), Tensor(), Tensor(), true); },
                           {xl, normal_leaf64({2}, 7)}));
  Tensor x2 = normal_leaf64({5, 3}, 4);
  EXPECT_TRUE(gradcheck_ok([](V t) { return batch_norm(t[0], Tensor(), t[1], Tensor(), Tensor(), true); },
                           {x2, normal_leaf64({3}, 5)}));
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

/// Inputs of an f32-against-f64 case: f64 tensors holding f32 values, so both precisions see the same data.
struct NormCase {
  Tensor x, w, b, gy;
};
NormCase norm_case(Generator& g, const Shape& shape, double mean, double std) {
  const int64_t C = shape[1];
  NormCase c;
  c.x = randn(shape, g, mean, std, DType::f32).to(DType::f64);
  c.w = randn({C}, g, 1.0, 0.2, DType::f64);
  c.b = randn({C}, g, 0.0, 1.0, DType::f64);
  c.gy = randn(shape, g, 0.0, 1.0, DType::f32).to(DType::f64);
  return c;
}

/// {y, dx, dw, db} of y = op(x, w, b) and y.backward(gy) in dtype dt.
template <class Op>
std::vector<Tensor> norm_outputs(const NormCase& c, DType dt, Op&& op) {
  // detach(): to(f64) of an f64 tensor returns it, and marking it would make a later to(f32) a non-leaf.
  Tensor x = c.x.detach().to(dt).set_requires_grad(), w = c.w.detach().to(dt).set_requires_grad();
  Tensor b = c.b.detach().to(dt).set_requires_grad();
  Tensor y = op(x, w, b);
  y.backward(c.gy.to(dt));
  return {y.detach(), x.grad(), w.grad(), b.grad()};
}

Tensor bn_train(const Tensor& x, const Tensor& w, const Tensor& b) {
  return batch_norm(x, w, b, Tensor(), Tensor(), true);
}

/// max |got - want| / max |want| over the tensor (compared in f64).
double max_rel_diff(const Tensor& got, const Tensor& want) {
  const Tensor w64 = want.to(DType::f64);
  return max(abs(sub(got.to(DType::f64), w64))).item<double>() / max(abs(w64)).item<double>();
}

// Data whose mean is large against its spread (here 4000 vs 1): computing y = a x + c or dx = k1 gy + k2 x +
// k3 directly cancels two terms of size ~|mean| / std and loses ~eps * 4000 relative accuracy (about 5e-4);
// centring on the rounded mean and correcting in double keeps f32 within a few ulps of f64.
TEST(OpsNorm, BatchNormFloat32AccurateForLargeMeans) {
  Generator g(5);
  for (const Shape& shape : {Shape{2, 3, 40, 50}, Shape{64, 3}}) {
    const NormCase c = norm_case(g, shape, 4000.0, 1.0);
    const std::vector<Tensor> f32 = norm_outputs(c, DType::f32, bn_train);
    const std::vector<Tensor> f64 = norm_outputs(c, DType::f64, bn_train);
    for (size_t i = 0; i < 4; ++i)
      EXPECT_LE(max_rel_diff(f32[i], f64[i]), 1e-5) << shape_str(shape) << " output " << i;
  }
}

// Row lengths around the kernel table's short-run cut-off (16), the vector widths and the 1024-value blocks,
// in both orders of work (batch-major below 512 values a row, channel by channel above): f32 against f64.
TEST(OpsNorm, BatchNormFloat32OddRowLengthsMatchFloat64) {
  Generator g(9);
  for (const int64_t S : {1, 15, 16, 17, 31, 33, 511, 513, 2047, 2049}) {
    const NormCase c = norm_case(g, {3, 2, S}, 2.0, 3.0);
    const std::vector<Tensor> f32 = norm_outputs(c, DType::f32, bn_train);
    const std::vector<Tensor> f64 = norm_outputs(c, DType::f64, bn_train);
    for (size_t i = 0; i < 4; ++i)
      EXPECT_LE(max_rel_diff(f32[i], f64[i]), 1e-5) << "S=" << S << " output " << i;
  }
}

/// One process: the sum over all processes is the value itself.
class SingleProcessReducer final : public StatReducer {
 public:
  void sum(double*, int64_t) override {}
};

// sync_batch_norm normalises about the rounded mean too (shared row passes with batch_norm), so large means
// keep f32 within the same bound of f64, and f32 sync_batch_norm with one process tracks batch_norm closely.
TEST(OpsNorm, SyncBatchNormFloat32AccurateForLargeMeans) {
  Generator g(6);
  auto red = std::make_shared<SingleProcessReducer>();
  auto sync = [&](const Tensor& x, const Tensor& w, const Tensor& b) {
    return sync_batch_norm(x, w, b, Tensor(), Tensor(), 0.1, 1e-5, red);
  };
  const NormCase c = norm_case(g, {2, 3, 40, 50}, 4000.0, 1.0);
  const std::vector<Tensor> f32 = norm_outputs(c, DType::f32, sync), f64 = norm_outputs(c, DType::f64, sync);
  const std::vector<Tensor> bn32 = norm_outputs(c, DType::f32, bn_train);
  for (size_t i = 0; i < 4; ++i) {
    EXPECT_LE(max_rel_diff(f32[i], f64[i]), 1e-5) << "against f64, output " << i;
    EXPECT_LE(max_rel_diff(f32[i], bn32[i]), 1e-5) << "against f32 batch_norm, output " << i;
  }
}

TEST(OpsNorm, BatchNormErrors) {
  Tensor x = ones({2, 3, 4});
  EXPECT_THROW(batch_norm(ones({3}), Tensor(), Tensor(), Tensor(), Tensor(), true), Error);
  EXPECT_THROW(batch_norm(x, ones({4}), Tensor(), Tensor(), Tensor(), true), Error);
  EXPECT_THROW(batch_norm(x, Tensor(), Tensor(), ones({3}), Tensor(), true), Error);
  EXPECT_THROW(batch_norm(x, ones({3}, DType::f64), Tensor(), Tensor(), Tensor(), true), Error);
  EXPECT_THROW(batch_norm(ones({1, 3}), Tensor(), Tensor(), Tensor(), Tensor(), true),
               Error);  // 1 value/channel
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
  Tensor x64 = normal_leaf64({4, 3, 2}, 6), w64 = normal_leaf64({4}, 7), b64 = normal_leaf64({4}, 8);
  EXPECT_TRUE(
      gradcheck_ok([](V t) { return layer_norm(t[0].transpose(0, 2), 1, t[1], t[2]); }, {x64, w64, b64}));
  EXPECT_TRUE(
      gradcheck_ok([](V t) { return layer_norm(t[0].transpose(1, 2), 2, Tensor(), Tensor()); }, {x64}));
  EXPECT_THROW(layer_norm(x, 0, Tensor(), Tensor()), Error);
  EXPECT_THROW(layer_norm(x, 1, ones({4}), Tensor()), Error);
}

}  // namespace
}  // namespace kg

// matmul / bmm / linear: values against naive loops (f32 GEMM path and f64 ref path, transposed and broadcast
// operands), f32 gradients against f64 ones (the batch-fold GEMM paths), gradchecks in f64, errors.
#include <gtest/gtest.h>

#include "core/ops.h"
#include "test_util.h"

namespace kg {
namespace {

using test::all_close;
using test::gradcheck_ok;
using test::normal_leaf64;
using V = const std::vector<Tensor>&;

/// Naive (M, K) x (K, N) in double on the last two dims of contiguous 2-D tensors.
Tensor naive_mm(const Tensor& a, const Tensor& b) {
  const int64_t M = a.size(0), K = a.size(1), N = b.size(1);
  const std::vector<double> x = a.to_vector<double>(), y = b.to_vector<double>();
  std::vector<double> r(static_cast<size_t>(M * N), 0.0);
  for (int64_t i = 0; i < M; ++i)
    for (int64_t j = 0; j < N; ++j)
      for (int64_t p = 0; p < K; ++p) r[i * N + j] += x[i * K + p] * y[p * N + j];
  return from_vector(r, {M, N}).to(a.dtype());
}

TEST(OpsLinalg, MatmulMatchesNaiveLoops) {
  Generator g(1);
  for (DType dt : {DType::f32, DType::f64}) {
    Tensor a = randn({37, 53}, g, 0, 1, dt), b = randn({53, 29}, g, 0, 1, dt);
    EXPECT_TRUE(all_close(matmul(a, b), naive_mm(a, b), 1e-4, 1e-4));
    // Transposed views go to the GEMM as flags; the result must not change.
    Tensor at = a.transpose(0, 1).contiguous().transpose(0, 1);
    Tensor bt = b.transpose(0, 1).contiguous().transpose(0, 1);
    EXPECT_TRUE(all_close(matmul(at, bt), naive_mm(a, b), 1e-4, 1e-4));
    // A sliced operand (row stride larger than its width) and a stepped one (needs a copy).
    Tensor big = randn({37, 80}, g, 0, 1, dt);
    EXPECT_TRUE(all_close(matmul(big.slice(1, 10, 63), b), naive_mm(big.slice(1, 10, 63).contiguous(), b),
                          1e-4, 1e-4));
    Tensor stepped = randn({53, 58}, g, 0, 1, dt).slice(1, 0, 58, 2);
    EXPECT_TRUE(all_close(matmul(a, stepped), naive_mm(a, stepped.contiguous()), 1e-4, 1e-4));
  }
}

TEST(OpsLinalg, LargeSgemmPath) {
  Generator g(2);
  Tensor a = randn({150, 300}, g), b = randn({300, 170}, g);
  EXPECT_TRUE(all_close(matmul(a, b), naive_mm(a, b), 1e-4, 1e-3));
}

TEST(OpsLinalg, BatchBroadcastAndVectors) {
  Generator g(3);
  Tensor a = randn({2, 1, 4, 5}, g), b = randn({3, 5, 6}, g);
  Tensor c = matmul(a, b);
  ASSERT_EQ(c.shape(), (Shape{2, 3, 4, 6}));
  for (int64_t i = 0; i < 2; ++i)
    for (int64_t j = 0; j < 3; ++j)
      EXPECT_TRUE(all_close(c.select(0, i).select(0, j),
                            naive_mm(a.select(0, i).select(0, 0), b.select(0, j)), 1e-5, 1e-5));
  Tensor v = randn({5}, g), w = randn({5}, g), m = randn({4, 5}, g);
  EXPECT_EQ(matmul(v, w).dim(), 0);
  EXPECT_NEAR(matmul(v, w).item(), naive_mm(v.view({1, 5}), w.view({5, 1})).item(), 1e-5);
  EXPECT_EQ(matmul(m, v).shape(), (Shape{4}));
  EXPECT_EQ(matmul(v, b).shape(), (Shape{3, 6}));
  EXPECT_TRUE(
      all_close(matmul(v, b).select(0, 1), naive_mm(v.view({1, 5}), b.select(0, 1)).view({6}), 1e-5, 1e-5));
  // (B, M, K) x (K, N) folds into one tall GEMM: same values as per-batch products.
  Tensor x = randn({3, 7, 5}, g), y = randn({5, 4}, g);
  Tensor xy = matmul(x, y);
  for (int64_t i = 0; i < 3; ++i)
    EXPECT_TRUE(all_close(xy.select(0, i), naive_mm(x.select(0, i), y), 1e-5, 1e-5));
}

TEST(OpsLinalg, BmmAndLinearValues) {
  Generator g(4);
  Tensor a = randn({4, 3, 6}, g), b = randn({4, 6, 2}, g);
  Tensor c = bmm(a, b);
  for (int64_t i = 0; i < 4; ++i)
    EXPECT_TRUE(all_close(c.select(0, i), naive_mm(a.select(0, i), b.select(0, i))));
  Tensor x = randn({2, 5, 6}, g), w = randn({3, 6}, g), bias = randn({3}, g);
  Tensor y = linear(x, w, bias);
  ASSERT_EQ(y.shape(), (Shape{2, 5, 3}));
  Tensor ref = add(naive_mm(x.reshape({10, 6}), w.transpose(0, 1).contiguous()), bias).view({2, 5, 3});
  EXPECT_TRUE(all_close(y, ref, 1e-5, 1e-5));
  EXPECT_TRUE(all_close(linear(x.transpose(0, 1), w).transpose(0, 1), sub(ref, bias), 1e-5, 1e-5));
  EXPECT_EQ(linear(randn({6}, g), w, bias).shape(), (Shape{3}));
}

TEST(OpsLinalg, Gradchecks) {
  Tensor a = normal_leaf64({3, 4}, 1), b = normal_leaf64({5, 4}, 2), c = normal_leaf64({2, 1, 3, 4}, 3),
         d = normal_leaf64({3, 4, 2}, 4);
  Tensor v = normal_leaf64({4}, 5);
  EXPECT_TRUE(gradcheck_ok([](V t) { return matmul(t[0], t[1].transpose(0, 1)); }, {a, b}));
  EXPECT_TRUE(gradcheck_ok([](V t) { return matmul(t[0], t[1]); }, {c, d}));  // batch broadcast both ways
  EXPECT_TRUE(gradcheck_ok([](V t) { return matmul(t[0], t[1]); }, {a, d}));  // 2-D a batched by b
  Tensor v2 = normal_leaf64({2}, 11), v6 = normal_leaf64({6}, 12);
  EXPECT_TRUE(gradcheck_ok([](V t) { return matmul(t[0], t[1]); }, {d, v2}));
  EXPECT_TRUE(
      gradcheck_ok([](V t) { return matmul(t[0].transpose(0, 1), t[1].slice(0, 0, 6, 2)); }, {a, v6}));
  EXPECT_TRUE(gradcheck_ok([](V t) { return matmul(t[0], t[0]); }, {v}));
  Tensor e = normal_leaf64({3, 4, 5}, 6);
  EXPECT_TRUE(gradcheck_ok([](V t) { return bmm(t[0].transpose(1, 2), t[1]); }, {d, e}));
  Tensor x = normal_leaf64({4, 2, 4}, 7), w = normal_leaf64({3, 4}, 8), bias = normal_leaf64({3}, 9);
  EXPECT_TRUE(gradcheck_ok([](V t) { return linear(t[0].transpose(0, 1), t[1], t[2]); }, {x, w, bias}));
  EXPECT_TRUE(gradcheck_ok(
      [](V t) { return linear(t[0], t[1].transpose(0, 1).contiguous().transpose(0, 1)); }, {x, w}));
}

/// Gradients of the f32 GEMM path (folded batches, accumulated broadcast grads) against the f64 path.
TEST(OpsLinalg, Float32GradientsMatchFloat64) {
  Generator g(10);
  auto run = [](DType dt, const std::vector<Tensor>& in64, const std::function<Tensor(V)>& f) {
    std::vector<Tensor> in;
    for (const Tensor& t : in64) in.push_back(t.detach().to(dt).set_requires_grad());
    Tensor y = f(in);
    Generator gw(99);
    Tensor wgt = randn(y.shape(), gw, 0, 1, dt);
    sum(mul(y, wgt)).backward();
    std::vector<Tensor> gs;
    for (const Tensor& t : in) gs.push_back(t.grad().to(DType::f64));
    return gs;
  };
  const std::vector<std::pair<std::vector<Tensor>, std::function<Tensor(V)>>> cases = {
      {{randn({3, 40, 30}, g, 0, 1, DType::f64), randn({30, 20}, g, 0, 1, DType::f64)},
       [](V t) { return matmul(t[0], t[1]); }},
      {{randn({30, 40}, g, 0, 1, DType::f64), randn({3, 40, 20}, g, 0, 1, DType::f64)},
       [](V t) { return matmul(t[0], t[1]); }},
      {{randn({64, 3, 33}, g, 0, 1, DType::f64), randn({17, 33}, g, 0, 1, DType::f64),
        randn({17}, g, 0, 1, DType::f64)},
       [](V t) { return linear(t[0], t[1], t[2]); }},
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    const auto g32 = run(DType::f32, cases[i].first, cases[i].second);
    const auto g64 = run(DType::f64, cases[i].first, cases[i].second);
    for (size_t k = 0; k < g32.size(); ++k)
      EXPECT_TRUE(all_close(g32[k], g64[k], 1e-4, 1e-4)) << i << " " << k;
  }
}

TEST(OpsLinalg, EmptySizes) {
  EXPECT_EQ(matmul(ones({0, 3}), ones({3, 2})).shape(), (Shape{0, 2}));
  Tensor a = ones({2, 0}).set_requires_grad(), b = ones({0, 3}).set_requires_grad();
  Tensor c = matmul(a, b);  // K = 0: a zero matrix
  EXPECT_EQ(c.to_vector<float>(), std::vector<float>(6, 0.f));
  sum(c).backward();
  EXPECT_EQ(a.grad().shape(), (Shape{2, 0}));
  EXPECT_EQ(bmm(ones({0, 2, 3}), ones({0, 3, 4})).shape(), (Shape{0, 2, 4}));
  // An empty batch against a single matrix: that matrix's gradient is an empty sum, 0.
  Tensor w = ones({3, 4}).set_requires_grad();
  sum(matmul(ones({0, 2, 3}), w)).backward();
  EXPECT_EQ(w.grad().to_vector<float>(), std::vector<float>(12, 0.f));
  Tensor w1 = ones({4, 3, 1}).set_requires_grad();
  sum(conv1d_1x1(ones({0, 3, 5}), w1)).backward();
  EXPECT_EQ(w1.grad().to_vector<float>(), std::vector<float>(12, 0.f));
}

TEST(OpsLinalg, SecondBackwardThroughFreedGraphThrows) {
  Tensor a = ones({2, 2}).set_requires_grad();
  Tensor y = sum(linear(a, ones({3, 2})));
  y.backward();
  EXPECT_THROW(y.backward(), Error);
}

TEST(OpsLinalg, Errors) {
  Tensor a = ones({2, 3}), b = ones({4, 2});
  EXPECT_THROW(matmul(a, b), Error);
  EXPECT_THROW(matmul(ones({2, 2, 3}), ones({3, 3, 2})), Error);  // batch 2 vs 3
  EXPECT_THROW(matmul(a, ones({3, 2}, DType::f64)), Error);
  EXPECT_THROW(matmul(scalar_tensor(1.0), a), Error);
  EXPECT_THROW(matmul(ones({2, 3}, DType::i64), ones({3, 2}, DType::i64)), Error);
  EXPECT_THROW(bmm(a, ones({3, 2})), Error);
  EXPECT_THROW(bmm(ones({2, 2, 3}), ones({3, 3, 2})), Error);
  EXPECT_THROW(linear(a, ones({4, 2})), Error);
  EXPECT_THROW(linear(a, ones({4, 3}), ones({3})), Error);
}

TEST(OpsLinalg, CrossValuesAndBroadcast) {
  Tensor e1 = from_vector({1, 0, 0}, {3}), e2 = from_vector({0, 1, 0}, {3});
  EXPECT_EQ(cross(e1, e2).to_vector<float>(), (std::vector<float>{0, 0, 1}));
  EXPECT_EQ(cross(e2, e1).to_vector<float>(), (std::vector<float>{0, 0, -1}));
  Tensor a = from_vector({1, 2, 3, 4, 5, 6}, {2, 3}), b = from_vector({-1, 0.5f, 2}, {3});
  const std::vector<float> c = cross(a, b).to_vector<float>();
  EXPECT_EQ(c, (std::vector<float>{2 * 2 - 3 * 0.5f, 3 * -1 - 1 * 2, 1 * 0.5f - 2 * -1, 5 * 2 - 6 * 0.5f,
                                   6 * -1 - 4 * 2, 4 * 0.5f - 5 * -1}));
  // Along dim 0 of (3, N) equals along the last dim of the transpose.
  Tensor p = a.transpose(0, 1);  // (3, 2)
  EXPECT_TRUE(all_close(cross(p, b.unsqueeze(1), 0), cross(a, b).transpose(0, 1), 0, 0));
  EXPECT_THROW(cross(zeros({2, 4}), zeros({2, 4})), Error);
  EXPECT_THROW(cross(zeros({3}), zeros({3}, DType::f64)), Error);
  EXPECT_THROW(cross(zeros({3}, DType::i64), zeros({3}, DType::i64)), Error);
}

TEST(OpsLinalg, CrossGradcheck) {
  Tensor a = test::leaf64({4, 3}, 1), b = test::leaf64({3, 4}, 2);
  EXPECT_TRUE(gradcheck_ok([](const std::vector<Tensor>& v) { return cross(v[0], v[1].transpose(0, 1), 1); },
                           {a, b}));
  EXPECT_TRUE(gradcheck_ok([](const std::vector<Tensor>& v) { return cross(v[0].transpose(0, 1), v[1], 0); },
                           {a, b}));
}

}  // namespace
}  // namespace kg

// conv2d and conv1d_1x1: f32 values and gradients against the double reference loops, gradchecks in f64 with
// non-contiguous inputs, errors.
#include <gtest/gtest.h>

#include "core/kernels/ref/conv.h"
#include "core/ops.h"
#include "test_util.h"

namespace kg {
namespace {

using test::all_close;
using test::gradcheck_ok;
using test::normal_leaf64;
using V = const std::vector<Tensor>&;

struct Case {
  Shape x, w;
  Conv2dOptions o;
  bool bias;
};

Conv2dOptions opts(int64_t sh, int64_t sw, int64_t ph, int64_t pw, int64_t dh, int64_t dw) {
  Conv2dOptions o;
  o.stride_h = sh;
  o.stride_w = sw;
  o.pad_h = ph;
  o.pad_w = pw;
  o.dil_h = dh;
  o.dil_w = dw;
  return o;
}

const std::vector<Case>& cases() {
  static const std::vector<Case> c = {
      {{2, 3, 9, 11}, {4, 3, 3, 3}, opts(1, 1, 1, 1, 1, 1), true},
      {{1, 5, 12, 10}, {6, 5, 3, 2}, opts(2, 1, 1, 0, 1, 1), false},
      {{2, 4, 13, 13}, {3, 4, 3, 3}, opts(2, 2, 2, 2, 2, 2), true},
      {{1, 3, 16, 17}, {8, 3, 7, 7}, opts(2, 2, 3, 3, 1, 1), false},
      {{2, 7, 6, 5}, {5, 7, 1, 1}, opts(1, 1, 0, 0, 1, 1), true},
  };
  return c;
}

TEST(OpsConv, ValuesAndGradsMatchReferenceLoops) {
  Generator g(1);
  for (size_t i = 0; i < cases().size(); ++i) {
    const Case& c = cases()[i];
    Tensor x = randn(c.x, g).set_requires_grad(), w = randn(c.w, g).set_requires_grad();
    Tensor b = c.bias ? randn({c.w[0]}, g).set_requires_grad() : Tensor();
    Tensor y = conv2d(x, w, b, c.o);
    const Conv2dShape s = conv2d_shape(x, w, c.o);
    ASSERT_EQ(y.shape(), (Shape{s.B, s.O, s.OH(), s.OW()})) << i;
    // Reference in double.
    const Tensor x64 = x.detach().to(DType::f64), w64 = w.detach().to(DType::f64);
    const Tensor b64 = c.bias ? b.detach().to(DType::f64) : Tensor();
    Tensor yr = empty(y.shape(), DType::f64);
    ref::conv2d_forward_ref<double>(yr.data<double>(), x64.data<double>(), w64.data<double>(),
                                    c.bias ? b64.data<double>() : nullptr, s);
    EXPECT_TRUE(all_close(y, yr, 1e-4, 1e-4)) << "case " << i;
    Tensor gy = randn(y.shape(), g);
    y.backward(gy);
    const Tensor gy64 = gy.to(DType::f64);
    Tensor gx = empty(x.shape(), DType::f64), gw = empty(w.shape(), DType::f64),
           gb = empty({s.O}, DType::f64);
    ref::conv2d_backward_input_ref<double>(gx.data<double>(), gy64.data<double>(), w64.data<double>(), s);
    ref::conv2d_backward_weight_ref<double>(gw.data<double>(), gb.data<double>(), gy64.data<double>(),
                                            x64.data<double>(), s);
    EXPECT_TRUE(all_close(x.grad(), gx, 1e-4, 1e-4)) << "case " << i;
    EXPECT_TRUE(all_close(w.grad(), gw, 1e-4, 1e-3)) << "case " << i;
    if (c.bias) {
      EXPECT_TRUE(all_close(b.grad(), gb, 1e-4, 1e-3)) << "case " << i;
    }
  }
}

TEST(OpsConv, HandComputedValue) {
  // 1x1x3x3 input 1..9, 2x2 kernel of ones, stride 1, no pad: window sums.
  Tensor x = from_vector({1, 2, 3, 4, 5, 6, 7, 8, 9}, {1, 1, 3, 3});
  Tensor y = conv2d(x, ones({1, 1, 2, 2}), from_vector({0.5f}, {1}));
  EXPECT_EQ(y.to_vector<float>(), (std::vector<float>{12.5f, 16.5f, 24.5f, 28.5f}));
  // Padding 1, stride 2: corners see 4 values.
  Tensor z = conv2d(x, ones({1, 1, 3, 3}), Tensor(), 2, 1);
  EXPECT_EQ(z.to_vector<float>(), (std::vector<float>{12, 16, 24, 28}));
}

TEST(OpsConv, Gradchecks) {
  Tensor x = normal_leaf64({2, 5, 3, 2}, 1);  // permuted to a non-contiguous (2, 3, 5, 2) below
  Tensor w = normal_leaf64({2, 3, 3, 2}, 2), b = normal_leaf64({2}, 3);
  EXPECT_TRUE(gradcheck_ok(
      [](V t) {
        return conv2d(t[0].permute({0, 2, 1, 3}), t[1], t[2], 1, 1);
      },
      {x, w, b}));
  EXPECT_TRUE(gradcheck_ok(
      [](V t) {
        return conv2d(t[0].permute({0, 2, 1, 3}), t[1], t[2], opts(2, 1, 1, 2, 1, 2));
      },
      {x, w, b}));
  Tensor w1 = normal_leaf64({3, 3, 1, 1}, 4);
  EXPECT_TRUE(gradcheck_ok([](V t) { return conv2d(t[0].permute({0, 2, 1, 3}), t[1]); }, {x, w1}));
}

TEST(OpsConv, Pointwise1d) {
  Generator g(5);
  Tensor x = randn({3, 6, 40}, g), w = randn({4, 6, 1}, g), b = randn({4}, g);
  Tensor y = conv1d_1x1(x, w, b);
  ASSERT_EQ(y.shape(), (Shape{3, 4, 40}));
  Tensor ref = add(matmul(w.view({4, 6}), x), b.view({1, 4, 1}));
  EXPECT_TRUE(all_close(y, ref, 1e-5, 1e-5));
  // (B, N, C) transposed: no copy, same result; 2-D weights accepted.
  Tensor xt = x.transpose(1, 2).contiguous().transpose(1, 2);
  EXPECT_TRUE(all_close(conv1d_1x1(xt, w.view({4, 6}), b), ref, 1e-5, 1e-5));
  Tensor x64 = normal_leaf64({2, 7, 3}, 6), w64 = normal_leaf64({4, 3, 1}, 7), b64 = normal_leaf64({4}, 8);
  EXPECT_TRUE(
      gradcheck_ok([](V t) { return conv1d_1x1(t[0].transpose(1, 2), t[1], t[2]); }, {x64, w64, b64}));
  Tensor w2 = normal_leaf64({3, 4}, 9);
  EXPECT_TRUE(
      gradcheck_ok([](V t) { return conv1d_1x1(t[0].transpose(1, 2), t[1].transpose(0, 1)); }, {x64, w2}));
}

TEST(OpsConv, Errors) {
  Tensor x = ones({1, 3, 5, 5});
  EXPECT_THROW(conv2d(ones({3, 5, 5}), ones({2, 3, 3, 3})), Error);
  EXPECT_THROW(conv2d(x, ones({2, 4, 3, 3})), Error);               // channels
  EXPECT_THROW(conv2d(x, ones({2, 3, 7, 7})), Error);               // empty output
  EXPECT_THROW(conv2d(x, ones({2, 3, 3, 3}), ones({3})), Error);    // bias size
  EXPECT_THROW(conv2d(x, ones({2, 3, 3, 3}), Tensor(), 0), Error);  // stride 0
  EXPECT_THROW(conv2d(x, ones({2, 3, 3, 3}, DType::f64)), Error);
  EXPECT_THROW(conv1d_1x1(ones({2, 3, 4}), ones({5, 2, 1})), Error);
  EXPECT_THROW(conv1d_1x1(ones({2, 3, 4}), ones({5, 3, 3})), Error);
  EXPECT_THROW(conv1d_1x1(ones({3, 4}), ones({5, 3})), Error);
}

}  // namespace
}  // namespace kg

// Autograd engine: accumulation, broadcasting reduction, deep chains, graph freeing, misuse errors.
#include <gtest/gtest.h>

#include "core/autograd/node.h"
#include "core/ops.h"
#include "test_util.h"

namespace kg {
namespace {

TEST(Autograd, SimpleChainAndAccumulation) {
  Tensor x = from_vector({1.f, 2.f, 3.f}, {3}).set_requires_grad();
  Tensor y = sum(mul(x, x));  // dy/dx = 2x
  y.backward();
  EXPECT_EQ(x.grad().to_vector<float>(), (std::vector<float>{2, 4, 6}));
  sum(x).backward();  // accumulates
  EXPECT_EQ(x.grad().to_vector<float>(), (std::vector<float>{3, 5, 7}));
  x.zero_grad();
  EXPECT_FALSE(x.grad().defined());
}

TEST(Autograd, SharedSubexpressionGetsSummedGradient) {
  Tensor x = from_vector({2.f}, {1}).set_requires_grad();
  Tensor a = mul(x, 3.0);
  Tensor y = add(mul(a, a), a);  // y = 9x^2 + 3x -> 18x + 3
  y.backward(ones({1}));
  EXPECT_FLOAT_EQ(x.grad().item<float>(), 39.f);
}

TEST(Autograd, BroadcastGradientsAreReducedToInputShape) {
  Tensor a = ones({2, 3}).set_requires_grad();
  Tensor b = from_vector({1.f, 2.f, 3.f}, {3}).set_requires_grad();
  Tensor c = full({2, 1}, 2.0).set_requires_grad();
  sum(mul(add(a, b), c)).backward();
  EXPECT_EQ(b.grad().shape(), (Shape{3}));
  EXPECT_EQ(b.grad().to_vector<float>(), (std::vector<float>{4, 4, 4}));
  EXPECT_EQ(c.grad().shape(), (Shape{2, 1}));
  EXPECT_EQ(c.grad().to_vector<float>(), (std::vector<float>{9, 9}));
}

TEST(Autograd, TenThousandOpChainDoesNotRecurse) {
  Tensor x = from_vector({1.f}, {1}).set_requires_grad();
  Tensor y = x;
  for (int i = 0; i < 10000; ++i) y = add(y, 0.0);
  y = mul(y, 2.0);
  sum(y).backward();
  EXPECT_FLOAT_EQ(x.grad().item<float>(), 2.f);
}

TEST(Autograd, SecondBackwardThroughFreedGraphThrows) {
  Tensor x = from_vector({1.f, 2.f}, {2}).set_requires_grad();
  Tensor y = sum(mul(x, x));
  y.backward();
  EXPECT_THROW(y.backward(), Error);
  Tensor z = sum(mul(x, x));
  x.zero_grad();
  z.backward(Tensor(), /*retain_graph=*/true);
  z.backward();
  EXPECT_EQ(x.grad().to_vector<float>(), (std::vector<float>{4, 8}));
}

TEST(Autograd, MisuseErrors) {
  Tensor x = from_vector({1.f, 2.f}, {2}).set_requires_grad();
  Tensor y = mul(x, 2.0);
  EXPECT_THROW(y.backward(), Error);                    // non-scalar without gradient
  EXPECT_THROW(y.backward(ones({3})), Error);           // gradient of the wrong shape
  EXPECT_THROW(zeros({2}).backward(ones({2})), Error);  // does not require grad
  EXPECT_THROW(y.set_requires_grad(), Error);           // not a leaf
  EXPECT_THROW(arange(3).set_requires_grad(), Error);   // integer leaf
  EXPECT_THROW(add_(x, ones({2})), Error);              // in-place on a leaf that requires grad
}

TEST(Autograd, NoGradGuardAndDetach) {
  Tensor x = ones({2}).set_requires_grad();
  {
    NoGradGuard ng;
    Tensor y = mul(x, 3.0);
    EXPECT_FALSE(y.requires_grad());
    EXPECT_FALSE(GradMode::is_enabled());
  }
  EXPECT_TRUE(GradMode::is_enabled());
  Tensor d = mul(x, 3.0).detach();
  EXPECT_FALSE(d.requires_grad());
  EXPECT_TRUE(d.is_leaf());
}

TEST(Autograd, RetainGradOnNonLeaf) {
  Tensor x = from_vector({1.f, 2.f}, {2}).set_requires_grad();
  Tensor h = mul(x, 3.0);
  h.retain_grad();
  sum(mul(h, h)).backward();
  EXPECT_EQ(h.grad().to_vector<float>(), (std::vector<float>{6, 12}));
  EXPECT_EQ(x.grad().to_vector<float>(), (std::vector<float>{18, 36}));
}

TEST(Autograd, BranchWithoutGradientIsSkipped) {
  // y depends on x only through a path whose gradient is undefined (a comparison feeds where()).
  Tensor x = from_vector({1.f, -1.f}, {2}).set_requires_grad();
  Tensor m = gt(x, 0.0);
  Tensor y = sum(where(m, mul(x, 2.0), zeros({2})));
  y.backward();
  EXPECT_EQ(x.grad().to_vector<float>(), (std::vector<float>{2, 0}));
}

TEST(Autograd, F64GradientsStayF64) {
  Tensor x = from_vector(std::vector<double>{1.0, 2.0}, {2}).set_requires_grad();
  sum(exp(x)).backward();
  EXPECT_EQ(x.grad().dtype(), DType::f64);
  EXPECT_NEAR(x.grad().to_vector<double>()[1], std::exp(2.0), 1e-12);
}

}  // namespace
}  // namespace kg

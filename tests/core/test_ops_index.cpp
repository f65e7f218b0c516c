// gather / index_select / scatter_add, gather_neighbors / gather_points, masked_select / masked_fill: values
// against naive loops, gradchecks with non-contiguous inputs, repeated indices in backward, bounds errors.
#include <gtest/gtest.h>

#include <functional>

#include "core/ops.h"
#include "test_util.h"

namespace kg {
namespace {

using test::all_close;
using test::gradcheck_ok;
using test::leaf64;
using test::rand_index;
using Fn = std::function<Tensor(const std::vector<Tensor>&)>;

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(OpsIndex, GatherMatchesTorchSemantics) {
  Tensor x = from_vector({1, 2, 3, 4, 5, 6}, {2, 3});
  Tensor i1 = from_vector(std::vector<int64_t>{2, 0, 1, 1}, {2, 2});
  EXPECT_EQ(gather(x, 1, i1).to_vector<float>(), (std::vector<float>{3, 1, 5, 5}));
  Tensor i0 = from_vector(std::vector<int64_t>{1, 0, 1}, {1, 3});
  EXPECT_EQ(gather(x, 0, i0).to_vector<float>(), (std::vector<float>{4, 2, 6}));
  // Naive 3-d loop, strided x, every dim.
  Generator g(1);
  Tensor y = randn({5, 4, 6}, g).permute({1, 0, 2});  // (4, 5, 6), non-contiguous
  const Tensor yc = y.contiguous();
  const std::vector<float> yv = yc.to_vector<float>();
  for (int64_t dim = 0; dim < 3; ++dim) {
    Shape is = {3, 4, 5};
    Tensor idx = rand_index(is, y.size(dim), 10 + static_cast<uint64_t>(dim));
    const std::vector<int64_t> iv = idx.to_vector<int64_t>();
    const std::vector<float> out = gather(y, dim, idx).to_vector<float>();
    int64_t k = 0;
    for (int64_t a = 0; a < 3; ++a)
      for (int64_t b = 0; b < 4; ++b)
        for (int64_t c = 0; c < 5; ++c, ++k) {
          int64_t p[3] = {a, b, c};
          p[dim] = iv[static_cast<size_t>(k)];
          EXPECT_EQ(out[static_cast<size_t>(k)], yv[static_cast<size_t>((p[0] * 5 + p[1]) * 6 + p[2])]);
        }
  }
  Tensor li = from_vector(std::vector<int64_t>{1, 2}, {2, 1});
  EXPECT_EQ(gather(zeros({2, 3}, DType::i64), 1, li).dtype(), DType::i64);
}

TEST(OpsIndex, GatherGradcheckWithRepeatedIndices) {
  Tensor x = leaf64({4, 5}, 2);
  Tensor idx = from_vector(std::vector<int64_t>{0, 0, 3, 1, 1, 1, 2, 3, 3}, {3, 3});  // repeats: grads add up
  EXPECT_TRUE(gradcheck_ok(
      [idx](const std::vector<Tensor>& v) { return gather(v[0].transpose(0, 1), 1, idx); }, {x}));
  EXPECT_TRUE(gradcheck_ok([idx](const std::vector<Tensor>& v) { return gather(v[0], 0, idx); }, {x}));
  Tensor y = from_vector({1, 2, 3}, {3}).set_requires_grad();
  sum(gather(y, 0, from_vector(std::vector<int64_t>{2, 2, 0, 2}, {4}))).backward();
  EXPECT_EQ(y.grad().to_vector<float>(), (std::vector<float>{1, 0, 3}));
}

TEST(OpsIndex, GatherErrorsNameValueAndDim) {
  Tensor x = zeros({2, 3});
  const std::string e = error_of([&] { gather(x, 1, from_vector(std::vector<int64_t>{0, 3}, {1, 2})); });
  EXPECT_NE(e.find("gather"), std::string::npos) << e;
  EXPECT_NE(e.find("index value 3"), std::string::npos) << e;
  EXPECT_NE(e.find("of size 3"), std::string::npos) << e;
  EXPECT_THROW(gather(x, 1, from_vector(std::vector<int64_t>{-1}, {1, 1})), Error);
  EXPECT_THROW(gather(x, 1, zeros({2, 2}, DType::i32)), Error);  // not i64
  EXPECT_THROW(gather(x, 1, zeros({2}, DType::i64)), Error);     // ndim
  EXPECT_THROW(gather(x, 1, zeros({3, 1}, DType::i64)), Error);  // larger than x in a non-gathered dim
  EXPECT_THROW(gather(x, 2, zeros({2, 1}, DType::i64)), Error);
}

TEST(OpsIndex, IndexSelectValuesAndGrad) {
  Generator g(3);
  Tensor x = randn({3, 4, 5}, g);
  Tensor idx = from_vector(std::vector<int64_t>{3, 0, 3}, {3});
  Tensor out = index_select(x, 1, idx);
  ASSERT_EQ(out.shape(), (Shape{3, 3, 5}));
  EXPECT_TRUE(all_close(out.select(1, 0), x.select(1, 3), 0, 0));
  EXPECT_TRUE(all_close(out.select(1, 1), x.select(1, 0), 0, 0));
  EXPECT_TRUE(
      all_close(index_select(x.transpose(0, 2), 0, idx).select(0, 2), x.select(2, 3).transpose(0, 1), 0, 0));
  Tensor a = leaf64({4, 5}, 4);
  EXPECT_TRUE(gradcheck_ok(
      [idx](const std::vector<Tensor>& v) { return index_select(v[0].transpose(0, 1), 1, idx); }, {a}));
  EXPECT_TRUE(gradcheck_ok([idx](const std::vector<Tensor>& v) { return index_select(v[0], 0, idx); }, {a}));
  Tensor big = zeros({2, 3000}).set_requires_grad();  // inner > one backward chunk
  sum(index_select(big.unsqueeze(0), 1, from_vector(std::vector<int64_t>{1, 1}, {2}))).backward();
  EXPECT_EQ(sum(big.grad().select(0, 1)).item(), 6000.0);
  EXPECT_EQ(sum(big.grad().select(0, 0)).item(), 0.0);
  EXPECT_THROW(index_select(x, 1, from_vector(std::vector<int64_t>{4}, {1})), Error);
  EXPECT_THROW(index_select(x, 1, zeros({1, 1}, DType::i64)), Error);
  EXPECT_THROW(index_select(x, 3, idx), Error);
}

TEST(OpsIndex, ScatterAddInPlaceAndDifferentiable) {
  Tensor self = zeros({2, 4});
  Tensor idx = from_vector(std::vector<int64_t>{0, 3, 0, 1, 1, 1}, {2, 3});
  Tensor src = from_vector({1, 2, 3, 4, 5, 6}, {2, 3});
  scatter_add_(self, 1, idx, src);
  EXPECT_EQ(self.to_vector<float>(), (std::vector<float>{4, 0, 0, 2, 0, 15, 0, 0}));
  Tensor s = leaf64({3, 4}, 5), r = leaf64({4, 3}, 6);  // src larger than index in dim 0: zero-padded grad
  Tensor ix = from_vector(std::vector<int64_t>{2, 0, 1, 2, 2, 2}, {3, 2});
  EXPECT_TRUE(gradcheck_ok(
      [ix](const std::vector<Tensor>& v) {
        return scatter_add(v[0].slice(1, 0, 2), 0, ix, v[1].transpose(0, 1));
      },
      {s, r}));
  Tensor leaf = zeros({2}).set_requires_grad();
  EXPECT_THROW(scatter_add_(leaf, 0, zeros({1}, DType::i64), zeros({1})), Error);  // would corrupt the graph
  EXPECT_THROW(scatter_add_(zeros({2}), 0, from_vector(std::vector<int64_t>{2}, {1}), zeros({1})), Error);
  EXPECT_THROW(scatter_add_(zeros({2}), 0, zeros({2}, DType::i64), zeros({1})), Error);
  EXPECT_THROW(scatter_add_(zeros({2}), 0, zeros({1}, DType::i64), zeros({1}, DType::f64)), Error);
}

TEST(OpsIndex, GatherNeighborsMatchesNaive) {
  Generator g(7);
  const int64_t B = 2, C = 5, N = 37, M = 11, K = 4;
  Tensor feats = randn({B, N, C}, g).transpose(1, 2);  // non-contiguous (B, C, N)
  Tensor idx = rand_index({B, M, K}, N, 8);
  Tensor out = gather_neighbors(feats, idx);
  ASSERT_EQ(out.shape(), (Shape{B, C, M, K}));
  const std::vector<float> f = feats.contiguous().to_vector<float>(), o = out.to_vector<float>();
  const std::vector<int64_t> iv = idx.to_vector<int64_t>();
  for (int64_t b = 0; b < B; ++b)
    for (int64_t c = 0; c < C; ++c)
      for (int64_t m = 0; m < M; ++m)
        for (int64_t k = 0; k < K; ++k)
          ASSERT_EQ(o[static_cast<size_t>(((b * C + c) * M + m) * K + k)],
                    f[static_cast<size_t>((b * C + c) * N + iv[static_cast<size_t>((b * M + m) * K + k)])]);
  Tensor pidx = rand_index({B, M}, N, 9);
  Tensor pts = gather_points(feats, pidx);
  ASSERT_EQ(pts.shape(), (Shape{B, C, M}));
  EXPECT_TRUE(all_close(pts, gather_neighbors(feats, pidx.unsqueeze(2)).squeeze(3), 0, 0));
  Tensor li = gather_points(zeros({1, 2, 3}, DType::i64), from_vector(std::vector<int64_t>{2}, {1, 1}));
  EXPECT_EQ(li.dtype(), DType::i64);
}

TEST(OpsIndex, ParallelBackwardsMatchNaiveAccumulation) {
  // Sizes large enough that the row-parallel scatters really split across threads, many repeated indices;
  // against a serial double-precision accumulation.
  Generator g(10);
  const int64_t B = 2, C = 40, N = 300, M = 100, K = 16;
  Tensor feats = randn({B, C, N}, g).set_requires_grad();
  Tensor idx = rand_index({B, M, K}, N, 11);
  Tensor w = randn({B, C, M, K}, g);
  sum(gather_neighbors(feats, idx) * w).backward();
  const std::vector<int64_t> iv = idx.to_vector<int64_t>();
  const std::vector<float> wv = w.to_vector<float>();
  std::vector<double> ref(static_cast<size_t>(B * C * N), 0.0);
  for (int64_t b = 0; b < B; ++b)
    for (int64_t c = 0; c < C; ++c)
      for (int64_t j = 0; j < M * K; ++j)
        ref[static_cast<size_t>((b * C + c) * N + iv[static_cast<size_t>(b * M * K + j)])] +=
            wv[static_cast<size_t>((b * C + c) * M * K + j)];
  EXPECT_TRUE(all_close(feats.grad(), from_vector(ref, {B, C, N}).to(DType::f32), 1e-5, 1e-5));
  // The same gradient through the general gather (lines in parallel).
  Tensor f2 = feats.detach().clone().set_requires_grad();
  Tensor gi = idx.reshape({B, 1, M * K}).expand({B, C, M * K});
  sum(gather(f2, 2, gi).reshape({B, C, M, K}) * w).backward();
  EXPECT_TRUE(all_close(f2.grad(), feats.grad(), 1e-5, 1e-5));
  // index_select backward: the (outer, inner-chunk) items split across threads.
  Tensor x = randn({64, 50, 40}, g).set_requires_grad();
  Tensor sel = rand_index({80}, 50, 12);
  Tensor ws = randn({64, 80, 40}, g);
  sum(index_select(x, 1, sel) * ws).backward();
  const std::vector<int64_t> sv = sel.to_vector<int64_t>();
  const std::vector<float> wsv = ws.to_vector<float>();
  std::vector<double> rs(static_cast<size_t>(64 * 50 * 40), 0.0);
  for (int64_t o = 0; o < 64; ++o)
    for (int64_t l = 0; l < 80; ++l)
      for (int64_t j = 0; j < 40; ++j)
        rs[static_cast<size_t>((o * 50 + sv[static_cast<size_t>(l)]) * 40 + j)] +=
            wsv[static_cast<size_t>((o * 80 + l) * 40 + j)];
  EXPECT_TRUE(all_close(x.grad(), from_vector(rs, {64, 50, 40}).to(DType::f32), 1e-5, 1e-5));
}

TEST(OpsIndex, GatherNeighborsGradchecks) {
  Tensor feats = leaf64({2, 6, 3}, 12);  // used as (B=2, C=3, N=6) via transpose
  Tensor idx = from_vector(std::vector<int64_t>{0, 5, 5, 1, 2, 2, 3, 4, 0, 0, 1, 5}, {2, 3, 2});
  EXPECT_TRUE(gradcheck_ok(
      [idx](const std::vector<Tensor>& v) { return gather_neighbors(v[0].transpose(1, 2), idx); }, {feats}));
  Tensor pidx = from_vector(std::vector<int64_t>{4, 4, 0, 1, 5, 2}, {2, 3});
  EXPECT_TRUE(gradcheck_ok(
      [pidx](const std::vector<Tensor>& v) { return gather_points(v[0].transpose(1, 2), pidx); }, {feats}));
}

TEST(OpsIndex, GatherNeighborsErrors) {
  Tensor feats = zeros({2, 3, 10});
  Tensor idx = zeros({2, 4, 2}, DType::i64);
  std::vector<int64_t> bad(16, 0);
  bad[13] = 10;  // position (1, 2, 1)
  const std::string e = error_of([&] { gather_neighbors(feats, from_vector(bad, {2, 4, 2})); });
  EXPECT_NE(e.find("gather_neighbors"), std::string::npos) << e;
  EXPECT_NE(e.find("index value 10"), std::string::npos) << e;
  EXPECT_NE(e.find("(1, 2, 1)"), std::string::npos) << e;
  EXPECT_NE(e.find("size 10"), std::string::npos) << e;
  bad[13] = -1;
  EXPECT_THROW(gather_neighbors(feats, from_vector(bad, {2, 4, 2})), Error);
  EXPECT_THROW(gather_neighbors(feats, zeros({3, 4, 2}, DType::i64)), Error);  // B mismatch
  EXPECT_THROW(gather_neighbors(feats, zeros({2, 4}, DType::i64)), Error);     // not 3-d
  EXPECT_THROW(gather_neighbors(feats, zeros({2, 4, 2}, DType::i32)), Error);
  EXPECT_THROW(gather_neighbors(zeros({3, 10}), idx), Error);
  EXPECT_THROW(gather_points(feats, idx), Error);
  EXPECT_THROW(gather_points(feats, from_vector(std::vector<int64_t>{11, 0}, {2, 1})), Error);
}

TEST(OpsIndex, MaskedSelectAndFill) {
  Tensor x = from_vector({1, 2, 3, 4, 5, 6}, {2, 3});
  Tensor mask = gt(from_vector({1, 0, 1}, {3}), 0.0);  // broadcast over rows
  EXPECT_EQ(masked_select(x, mask).to_vector<float>(), (std::vector<float>{1, 3, 4, 6}));
  EXPECT_EQ(masked_select(x.transpose(0, 1), gt(x.transpose(0, 1), 2.5)).to_vector<float>(),
            (std::vector<float>{4, 5, 3, 6}));
  EXPECT_EQ(masked_fill(x, mask, -1.0).to_vector<float>(), (std::vector<float>{-1, 2, -1, -1, 5, -1}));
  Tensor a = leaf64({3, 4}, 13);
  Generator g(14);
  Tensor mk = gt(rand({4, 3}, g, 0.0, 1.0), 0.5);
  EXPECT_TRUE(gradcheck_ok(
      [mk](const std::vector<Tensor>& v) { return masked_select(v[0].transpose(0, 1), mk); }, {a}));
  EXPECT_TRUE(gradcheck_ok(
      [mk](const std::vector<Tensor>& v) { return masked_fill(v[0].transpose(0, 1), mk, 3.0); }, {a}));
  Tensor b = from_vector({1, 2}, {2, 1}).set_requires_grad();  // broadcast x: gradient summed back
  sum(masked_select(b, gt(from_vector({1, 1, 0}, {1, 3}), 0.0))).backward();
  EXPECT_EQ(b.grad().to_vector<float>(), (std::vector<float>{2, 2}));
  EXPECT_THROW(masked_select(x, zeros({3})), Error);
  EXPECT_THROW(masked_select(x, zeros({4}, DType::b8)), Error);
  EXPECT_THROW(masked_fill(x, zeros({3, 3}, DType::b8), 0.0), Error);
}

TEST(OpsIndex, OneHot) {
  Tensor l = from_vector(std::vector<int64_t>{2, 0, 1, 2}, {2, 2});
  Tensor o = one_hot(l, 3);
  ASSERT_EQ(o.shape(), (Shape{2, 2, 3}));
  EXPECT_EQ(o.dtype(), DType::i64);
  EXPECT_EQ(o.to_vector<int64_t>(), (std::vector<int64_t>{0, 0, 1, 1, 0, 0, 0, 1, 0, 0, 0, 1}));
  EXPECT_EQ(one_hot(l).shape(), (Shape{2, 2, 3}));  // inferred: max + 1
  EXPECT_EQ(one_hot(l, 4, DType::f32).to_vector<float>()[2], 1.f);
  EXPECT_THROW(one_hot(l, 2), Error);
  EXPECT_THROW(one_hot(from_vector(std::vector<int64_t>{-1}, {1}), 3), Error);
  EXPECT_THROW(one_hot(zeros({2}), 3), Error);
  EXPECT_THROW(one_hot(zeros({0}, DType::i64)), Error);
}

}  // namespace
}  // namespace kg

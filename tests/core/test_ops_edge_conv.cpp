// edge_bn_mish_max: forward, running stats and gradients against the composite gather -> sub -> batch_norm ->
// mish -> max (training and eval, with repeated neighbours), f64 gradchecks with a non-contiguous input,
// errors.
#include <gtest/gtest.h>

#include <functional>
#include <string>
#include <vector>

#include "core/ops.h"
#include "test_util.h"

namespace kg {
namespace {

using test::all_close;
using test::gradcheck_ok;
using test::rand_index;

Tensor composite(const Tensor& c, const Tensor& t, const Tensor& idx, const Tensor& w, const Tensor& b,
                 const Tensor& rm, const Tensor& rv, bool training) {
  const Tensor e = sub(c.unsqueeze(3), gather_neighbors(t, idx));
  return max(mish(batch_norm(e, w, b, rm, rv, training, 0.1, 1e-5)), 3).values;
}

struct Case {
  Tensor c, t, idx, w, b, rm, rv, g;
};

Case make_case(DType dt, uint64_t seed) {
  Generator gen(seed);
  const int64_t B = 2, O = 3, M = 20, N = 30, K = 5;
  Case k;
  k.c = randn({B, O, M}, gen, 0.5, 1.0, dt).set_requires_grad();
  k.t = randn({B, O, N}, gen, 0.0, 1.0, dt).set_requires_grad();
  k.idx = rand_index({B, M, K}, N, seed + 1);
  // Repeated neighbours give equal edges: the first of them must win the max (and its gradient).
  int64_t* p = k.idx.data<int64_t>();
  for (int64_t m = 0; m < B * M; m += 3) p[m * K + 3] = p[m * K + 1];
  k.w = randn({O}, gen, 1.0, 0.5, dt).set_requires_grad();
  k.b = randn({O}, gen, 0.0, 0.5, dt).set_requires_grad();
  k.rm = randn({O}, gen, 0.0, 0.3, dt);
  k.rv = rand({O}, gen, 0.5, 1.5, dt);
  k.g = randn({B, O, M}, gen, 0.0, 1.0, dt);
  return k;
}

void expect_matches_composite(bool training) {
  Case a = make_case(DType::f32, 7);
  const Tensor rm2 = a.rm.clone(), rv2 = a.rv.clone();
  const Tensor fused = edge_bn_mish_max(a.c, a.t, a.idx, a.w, a.b, a.rm, a.rv, training);
  sum(mul(fused, a.g)).backward();
  const std::vector<Tensor> g1 = {a.c.grad(), a.t.grad(), a.w.grad(), a.b.grad()};
  a.c.zero_grad();
  a.t.zero_grad();
  a.w.zero_grad();
  a.b.zero_grad();
  const Tensor ref = composite(a.c, a.t, a.idx, a.w, a.b, rm2, rv2, training);
  sum(mul(ref, a.g)).backward();
  EXPECT_TRUE(all_close(fused, ref, 1e-5, 1e-6));
  EXPECT_TRUE(all_close(a.rm, rm2, 1e-5, 1e-6));
  EXPECT_TRUE(all_close(a.rv, rv2, 1e-5, 1e-6));
  const std::vector<Tensor> g2 = {a.c.grad(), a.t.grad(), a.w.grad(), a.b.grad()};
  const char* names[] = {"centre", "feats", "weight", "bias"};
  for (size_t i = 0; i < 4; ++i) {
    ASSERT_TRUE(g1[i].defined() && g2[i].defined()) << names[i];
    EXPECT_TRUE(all_close(g1[i], g2[i], 1e-4, 1e-5)) << names[i];
  }
}

TEST(OpsGatherMax, EdgeBnMishMaxMatchesCompositeTraining) { expect_matches_composite(true); }

TEST(OpsGatherMax, EdgeBnMishMaxMatchesCompositeEval) { expect_matches_composite(false); }

TEST(OpsGatherMax, EdgeBnMishMaxRunningStatsMoveOnlyInTraining) {
  Case a = make_case(DType::f32, 9);
  const std::vector<float> rm0 = a.rm.to_vector<float>();
  NoGradGuard ng;
  edge_bn_mish_max(a.c, a.t, a.idx, a.w, a.b, a.rm, a.rv, false);
  EXPECT_EQ(a.rm.to_vector<float>(), rm0);
  edge_bn_mish_max(a.c, a.t, a.idx, a.w, a.b, a.rm, a.rv, true);
  EXPECT_NE(a.rm.to_vector<float>(), rm0);
}

TEST(OpsGatherMax, EdgeBnMishMaxGradcheckF64Training) {
  Generator gen(11);
  const Tensor c = randn({2, 2, 4}, gen, 0.3, 1.0, DType::f64).set_requires_grad();
  const Tensor t_nc = randn({2, 6, 2}, gen, 0.0, 1.0, DType::f64).set_requires_grad();  // (B, N, O)
  const Tensor w = randn({2}, gen, 1.0, 0.3, DType::f64).set_requires_grad();
  const Tensor b = randn({2}, gen, 0.0, 0.3, DType::f64).set_requires_grad();
  const Tensor idx = rand_index({2, 4, 3}, 6, 12);
  auto fn = [&](const std::vector<Tensor>& in) {
    // feats permuted to (B, O, N): a non-contiguous input.
    return edge_bn_mish_max(in[0], in[1].permute({0, 2, 1}), idx, in[2], in[3], Tensor(), Tensor(), true);
  };
  EXPECT_TRUE(gradcheck_ok(fn, {c, t_nc, w, b}));
}

TEST(OpsGatherMax, EdgeBnMishMaxGradcheckF64EvalWithoutAffine) {
  Generator gen(13);
  const Tensor c = randn({1, 3, 5}, gen, 0.3, 1.0, DType::f64).set_requires_grad();
  const Tensor t = randn({1, 3, 7}, gen, 0.0, 1.0, DType::f64).set_requires_grad();
  const Tensor rm = randn({3}, gen, 0.0, 0.3, DType::f64), rv = rand({3}, gen, 0.5, 1.5, DType::f64);
  const Tensor idx = rand_index({1, 5, 4}, 7, 14);
  auto fn = [&](const std::vector<Tensor>& in) {
    return edge_bn_mish_max(in[0], in[1], idx, Tensor(), Tensor(), rm, rv, false);
  };
  EXPECT_TRUE(gradcheck_ok(fn, {c, t}));
}

TEST(OpsGatherMax, EdgeBnMishMaxBadInputsThrow) {
  Generator gen(15);
  const Tensor c = randn({1, 2, 3}, gen), t = randn({1, 2, 5}, gen);
  const Tensor idx = rand_index({1, 3, 2}, 5, 16);
  Tensor bad = idx.clone();
  bad.data<int64_t>()[4] = 5;
  std::string msg;
  try {
    edge_bn_mish_max(c, t, bad, Tensor(), Tensor(), Tensor(), Tensor(), true);
  } catch (const Error& e) {
    msg = e.what();
  }
  EXPECT_NE(msg.find("out of range"), std::string::npos) << msg;
  EXPECT_THROW(edge_bn_mish_max(randn({1, 2, 4}, gen), t, idx, Tensor(), Tensor(), Tensor(), Tensor(), true),
               Error);
  EXPECT_THROW(edge_bn_mish_max(c, t.to(DType::f64), idx, Tensor(), Tensor(), Tensor(), Tensor(), true),
               Error);
  EXPECT_THROW(edge_bn_mish_max(c, t, idx.to(DType::i32), Tensor(), Tensor(), Tensor(), Tensor(), true),
               Error);
  EXPECT_THROW(edge_bn_mish_max(c, t, idx, randn({3}, gen), Tensor(), Tensor(), Tensor(), true), Error);
  EXPECT_THROW(edge_bn_mish_max(c, t, idx, Tensor(), Tensor(), zeros({2}), Tensor(), false), Error);
  // One edge per channel cannot give a batch variance.
  EXPECT_THROW(edge_bn_mish_max(randn({1, 2, 1}, gen), t, rand_index({1, 1, 1}, 5, 17), Tensor(), Tensor(),
                                Tensor(), Tensor(), true),
               Error);
}

}  // namespace
}  // namespace kg

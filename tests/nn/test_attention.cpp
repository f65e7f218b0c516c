// Attention block of paper eq. (1): shapes, parameter names, gradient flow to every parameter and both
// inputs, gates in (0, 1), f64 gradchecks of the functional core (image and point), errors.
#include "nn/kgpose/attention.h"

#include <gtest/gtest.h>

#include <cmath>
#include <set>
#include <string>

#include "core/check.h"
#include "core/ops.h"
#include "test_util.h"

namespace kg::nn::kgpose {
namespace {

using test::as_leaf64;

double abs_sum(const Tensor& t) {
  double s = 0;
  for (double v : t.to_vector<double>()) s += std::fabs(v);
  return s;
}

TEST(KgAttention, ShapesAndNames) {
  Generator gen(1);
  AttentionOptions o;
  o.x_channels = 32;
  o.y_channels = 7;
  ImageAttention img(o, gen);
  PointAttention pt(o, gen);
  const Tensor xi = randn({2, 32, 5, 6}, gen), yi = randn({2, 7, 5, 6}, gen);
  EXPECT_EQ(img(xi, yi).shape(), (Shape{2, 32, 5, 6}));
  const Tensor xp = randn({2, 32, 40}, gen), yp = randn({2, 7, 40}, gen);
  EXPECT_EQ(pt(xp, yp).shape(), (Shape{2, 32, 40}));

  std::set<std::string> keys;
  for (const auto& [k, v] : img.state_dict()) keys.insert(k);
  for (const char* k : {"conv.weight", "bn.weight", "bn.running_mean", "bn.num_batches_tracked",
                        "channel_gate.mlp.0.weight", "channel_gate.mlp.0.bias", "channel_gate.mlp.2.weight",
                        "spatial_gate.conv.weight", "spatial_gate.bn.running_var"})
    EXPECT_TRUE(keys.count(k)) << k;
  EXPECT_EQ(img.tensors().conv_w.shape(), (Shape{32, 39, 1, 1}));
  EXPECT_EQ(img.tensors().mlp0_w.shape(), (Shape{2, 32}));  // reduction 16
  EXPECT_EQ(img.tensors().sa_w.shape(), (Shape{1, 2, 7, 7}));
  EXPECT_EQ(pt.tensors().conv_w.shape(), (Shape{32, 39, 1}));
  EXPECT_EQ(pt.tensors().sa_w.shape(), (Shape{1, 2, 1}));
}

void expect_gradients_everywhere(Attention& m, const Shape& xs, const Shape& ys) {
  Generator gen(7);
  Tensor x = randn(xs, gen).set_requires_grad(true);
  Tensor y = randn(ys, gen).set_requires_grad(true);
  const Tensor out = m(x, y);
  sum(mul(out, randn(out.shape(), gen))).backward();
  ASSERT_TRUE(x.grad().defined());
  ASSERT_TRUE(y.grad().defined());
  EXPECT_GT(abs_sum(x.grad()), 0.0);
  EXPECT_GT(abs_sum(y.grad()), 0.0);
  for (const auto& [name, p] : m.named_parameters()) {
    ASSERT_TRUE(p.grad().defined()) << name;
    EXPECT_GT(abs_sum(p.grad()), 0.0) << name;
  }
}

TEST(KgAttention, GradientsReachEveryParameterAndBothInputs) {
  Generator gen(2);
  AttentionOptions o;
  // 64 channels -> 4 hidden MLP units (with a single unit, the ReLU can be dead for all descriptors).
  o.x_channels = 64;
  o.y_channels = 5;
  ImageAttention img(o, gen);
  expect_gradients_everywhere(img, {2, 64, 4, 5}, {2, 5, 4, 5});
  PointAttention pt(o, gen);
  expect_gradients_everywhere(pt, {2, 64, 30}, {2, 5, 30});
}

TEST(KgAttention, GatesLieInOpenUnitInterval) {
  Generator gen(3);
  AttentionOptions o;
  o.x_channels = 16;
  o.y_channels = 4;
  for (FeatureKind kind : {FeatureKind::image, FeatureKind::point}) {
    Attention m(kind, o, gen);
    const AttentionTensors t = m.tensors();
    const Tensor z =
        kind == FeatureKind::image ? randn({2, 16, 6, 5}, gen, 0.0, 3.0) : randn({2, 16, 50}, gen, 0.0, 3.0);
    const Tensor cg = channel_gate(z, t.mlp0_w, t.mlp0_b, t.mlp2_w, t.mlp2_b);
    const Tensor sg = spatial_gate(z, kind, t, true, 0.1);
    EXPECT_EQ(cg.size(1), 16);
    EXPECT_EQ(sg.size(1), 1);
    EXPECT_EQ(sg.numel() * 16, z.numel());
    for (const Tensor& g : {cg, sg})
      for (double v : g.to_vector<double>()) {
        EXPECT_GT(v, 0.0);
        EXPECT_LT(v, 1.0);
      }
  }
}

// Gradcheck of attention_forward in f64 w.r.t. x, y and every trained tensor; x is fed non-contiguous.
void gradcheck_kind(FeatureKind kind) {
  Generator gen(4);
  AttentionOptions o;
  o.x_channels = 4;
  o.y_channels = 2;
  o.reduction = 2;
  Attention m(kind, o, gen);
  const AttentionTensors h = m.tensors();
  const bool img = kind == FeatureKind::image;
  // x stored channels-last, permuted inside fn -> a non-contiguous input to the op chain.
  const Tensor x_cl = as_leaf64(img ? randn({2, 3, 4, 4}, gen) : randn({2, 5, 4}, gen));
  const Tensor y = as_leaf64(img ? randn({2, 2, 3, 4}, gen) : randn({2, 2, 5}, gen));
  std::vector<Tensor> in = {x_cl,
                            y,
                            as_leaf64(h.conv_w),
                            as_leaf64(randn({4}, gen, 1.0, 0.2)),
                            as_leaf64(randn({4}, gen)),
                            as_leaf64(h.mlp0_w),
                            as_leaf64(h.mlp0_b),
                            as_leaf64(h.mlp2_w),
                            as_leaf64(h.mlp2_b),
                            as_leaf64(h.sa_w),
                            as_leaf64(randn({1}, gen, 1.0, 0.2)),
                            as_leaf64(randn({1}, gen))};
  const Tensor rm = as_leaf64(h.bn_running_mean, false), rv = as_leaf64(h.bn_running_var, false);
  const Tensor srm = as_leaf64(h.sa_bn_running_mean, false), srv = as_leaf64(h.sa_bn_running_var, false);
  auto fn = [&](const std::vector<Tensor>& v) {
    AttentionTensors t{
        v[2], v[3],  v[4],  rm.clone(),  rv.clone(),  v[5],     v[6],    v[7], v[8],
        v[9], v[10], v[11], srm.clone(), srv.clone(), Tensor(), Tensor()};  // no num_batches_tracked counters
    const Tensor x = img ? v[0].permute({0, 3, 1, 2}) : v[0].permute({0, 2, 1});
    return attention_forward(x, v[1], kind, t, true, 0.1);
  };
  autograd::GradcheckOptions go;
  go.atol = 1e-5;
  EXPECT_TRUE(test::gradcheck_ok(fn, in, go));
}

TEST(KgAttention, GradcheckImageF64) { gradcheck_kind(FeatureKind::image); }
TEST(KgAttention, GradcheckPointF64) { gradcheck_kind(FeatureKind::point); }

TEST(KgAttention, EvalModeUsesRunningStats) {
  Generator gen(5);
  AttentionOptions o;
  o.x_channels = 8;
  o.y_channels = 3;
  PointAttention m(o, gen);
  m.eval();
  const Tensor x = randn({1, 8, 12}, gen), y = randn({1, 3, 12}, gen);
  // Eval mode: per-point outputs do not depend on the other points (no batch statistics).
  const Tensor full = m(x, y);
  const Tensor part = m(x.slice(2, 0, 6).contiguous(), y.slice(2, 0, 6).contiguous());
  EXPECT_TRUE(test::all_close(part, full.slice(2, 0, 6).contiguous(), 1e-5, 1e-6));
}

TEST(KgAttention, CountsBatchesTrackedInTrainingOnly) {
  Generator gen(21);
  AttentionOptions o;
  o.x_channels = 8;
  o.y_channels = 4;
  o.reduction = 2;
  PointAttention att(o, gen);
  const Tensor x = randn({2, 8, 10}, gen), y = randn({2, 4, 10}, gen);
  att.forward(x, y);
  att.forward(x, y);
  const TensorMap sd = att.state_dict();
  EXPECT_EQ(sd.at("bn.num_batches_tracked").item(), 2.0);
  EXPECT_EQ(sd.at("spatial_gate.bn.num_batches_tracked").item(), 2.0);
  att.eval();
  att.forward(x, y);
  EXPECT_EQ(att.state_dict().at("bn.num_batches_tracked").item(), 2.0);
}

TEST(KgAttention, BadInputsThrow) {
  Generator gen(6);
  AttentionOptions o;
  o.x_channels = 8;
  o.y_channels = 3;
  ImageAttention img(o, gen);
  PointAttention pt(o, gen);
  EXPECT_THROW(img(randn({2, 8, 4, 4}, gen), randn({2, 3, 4, 5}, gen)), Error);  // spatial mismatch
  EXPECT_THROW(img(randn({2, 8, 4, 4}, gen), randn({2, 4, 4, 4}, gen)), Error);  // y channels
  EXPECT_THROW(img(randn({2, 8, 16}, gen), randn({2, 3, 16}, gen)), Error);      // rank
  EXPECT_THROW(pt(randn({2, 8, 16}, gen), randn({3, 3, 16}, gen)), Error);       // batch
  AttentionOptions bad = o;
  bad.spatial_kernel = 4;
  EXPECT_THROW(ImageAttention(bad, gen), Error);
}

}  // namespace
}  // namespace kg::nn::kgpose

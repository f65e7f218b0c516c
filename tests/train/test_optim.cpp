// AdamW and OneCycleLR against a torch.optim trajectory (tests/fixtures/optim_adamw_onecycle.safetensors,
// made by scripts/gen_optim_fixtures.py), plus the decay rule, state round trips and errors.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>

#include "core/ops.h"
#include "core/serialize.h"
#include "test_util.h"
#include "train/adamw.h"
#include "train/one_cycle.h"

namespace kg::train {
namespace {

const char* kNames[] = {"layer.weight", "layer.bias", "bn.weight", "conv.weight"};

struct Fixture {
  TensorMap t;
  Fixture() : t(load_safetensors(std::string(KG_FIXTURE_DIR) + "/optim_adamw_onecycle.safetensors")) {}
  const Tensor& get(const std::string& k) const {
    auto it = t.find(k);
    if (it == t.end()) throw Error("fixture lacks " + k);
    return it->second;
  }
};

// The fixture's grouping: weights decay 0.05, the 1-D tensors none; per-group max_lr 0.05 / 0.03.
std::vector<NamedParameter> make_params(const Fixture& fx, DType dt) {
  std::vector<NamedParameter> ps;
  for (const char* n : kNames) {
    Tensor p = fx.get(std::string(n) + ".init").to(dt).contiguous().clone();
    p.set_requires_grad(true);
    ps.emplace_back(n, p);
  }
  return ps;
}

AdamWOptions fixture_options() {
  AdamWOptions o;
  o.lr = 1e-3;
  o.weight_decay = 0.05;
  return o;
}

OneCycleOptions fixture_schedule() {
  OneCycleOptions s;
  s.max_lrs = {0.05, 0.03};
  s.total_steps = 30;
  return s;
}

void quadratic_backward(const std::vector<NamedParameter>& ps, const Fixture& fx) {
  Tensor total;
  for (const auto& [n, p] : ps) {
    Tensor w = fx.get(n + ".w").to(p.dtype()), t = fx.get(n + ".t").to(p.dtype());
    Tensor l = add(sum(mul(w, square(sub(p, t)))), mul(sum(pow(p, 4.0)), 0.1));
    total = total.defined() ? add(total, l) : l;
  }
  total.backward();
}

// Largest |a - b| / |b| over elements with |b| >= 0.01 (printed for the report; smaller ones are covered by
// atol).
double max_rel_err(const Tensor& a, const Tensor& b) {
  const auto x = a.to_vector<double>(), y = b.to_vector<double>();
  double m = 0;
  for (size_t i = 0; i < x.size(); ++i)
    if (std::fabs(y[i]) >= 0.01) m = std::max(m, std::fabs(x[i] - y[i]) / std::fabs(y[i]));
  return m;
}

TEST(AdamWOneCycle, MatchesTorchTrajectoryF64ClosedLoop) {
  Fixture fx;
  auto ps = make_params(fx, DType::f64);
  AdamW opt(ps, fixture_options());
  ASSERT_EQ(opt.groups()[0].params.size(), 2u);  // layer.weight, conv.weight
  ASSERT_EQ(opt.groups()[1].params.size(), 2u);  // layer.bias, bn.weight
  OneCycleLR sched(opt, fixture_schedule());
  const Tensor lr = fx.get("lr"), beta1 = fx.get("beta1");
  for (int64_t s = 0; s < 30; ++s) {
    for (int g = 0; g < 2; ++g) {
      const double want_lr = lr.select(0, s).select(0, g).item();
      const double want_b1 = beta1.select(0, s).select(0, g).item();
      EXPECT_NEAR(opt.groups()[g].lr, want_lr, 1e-15 + 1e-12 * want_lr) << "step " << s << " group " << g;
      EXPECT_NEAR(opt.groups()[g].beta1, want_b1, 1e-14) << "step " << s << " group " << g;
    }
    opt.zero_grad();
    quadratic_backward(ps, fx);
    opt.step();
    sched.step();
    for (const auto& [n, p] : ps)
      ASSERT_TRUE(test::all_close(p, fx.get(n + ".traj").select(0, s), 1e-9, 1e-12)) << n << " step " << s;
  }
  double worst = 0;
  for (const auto& [n, p] : ps) worst = std::max(worst, max_rel_err(p, fx.get(n + ".traj").select(0, 29)));
  std::cout << "[ info ] f64 AdamW+OneCycle vs torch after 30 steps: max relative error " << worst << "\n";
}

TEST(AdamWOneCycle, MatchesTorchTrajectoryF32OpenLoop) {
  Fixture fx;
  auto ps = make_params(fx, DType::f32);
  AdamW opt(ps, fixture_options());
  OneCycleLR sched(opt, fixture_schedule());
  double worst = 0;
  for (int64_t s = 0; s < 30; ++s) {
    for (auto& [n, p] : ps) p.set_grad(fx.get(n + ".grad32").select(0, s).contiguous());
    opt.step();
    sched.step();
    for (const auto& [n, p] : ps) {
      ASSERT_TRUE(test::all_close(p, fx.get(n + ".traj32").select(0, s), 1e-6, 1e-7)) << n << " step " << s;
      worst = std::max(worst, max_rel_err(p, fx.get(n + ".traj32").select(0, s)));
    }
  }
  std::cout << "[ info ] f32 AdamW+OneCycle vs torch: max relative error " << worst << "\n";
}

TEST(AdamWOneCycle, LrScheduleEndpoints) {
  Tensor p = zeros({2, 2});
  p.set_requires_grad(true);
  AdamW opt({{"w", p}}, AdamWOptions{});
  OneCycleOptions o;
  o.max_lr = 0.1;
  o.total_steps = 100;
  OneCycleLR s(opt, o);
  EXPECT_DOUBLE_EQ(s.lr_at(0), 0.1 / 25);
  EXPECT_DOUBLE_EQ(s.lr_at(29), 0.1);  // end of phase 1 = 0.3 * 100 - 1
  EXPECT_NEAR(s.lr_at(99), 0.1 / 25 / 1e4, 1e-18);
  EXPECT_DOUBLE_EQ(s.momentum_at(0), 0.95);
  EXPECT_DOUBLE_EQ(s.momentum_at(29), 0.85);
  EXPECT_DOUBLE_EQ(s.momentum_at(99), 0.95);
  EXPECT_DOUBLE_EQ(opt.groups()[0].lr, 0.1 / 25);
  for (int i = 0; i < 100; ++i) s.step();
  EXPECT_THROW(s.step(), Error);  // torch raises too
}

TEST(AdamWOneCycle, SchedulerStateRoundTripAndMismatch) {
  Tensor p = zeros({3});
  p.set_requires_grad(true);
  AdamW a({{"w", p}}, AdamWOptions{}), b({{"w", p}}, AdamWOptions{});
  OneCycleOptions o;
  o.total_steps = 50;
  OneCycleLR sa(a, o), sb(b, o);
  for (int i = 0; i < 17; ++i) sa.step();
  sb.load_state(nlohmann::json::parse(sa.state().dump()));
  EXPECT_EQ(sb.last_step(), 17);
  EXPECT_EQ(b.groups()[0].lr, a.groups()[0].lr);
  EXPECT_EQ(b.groups()[0].beta1, a.groups()[0].beta1);
  o.total_steps = 60;
  OneCycleLR sc(b, o);
  try {
    sc.load_state(sa.state());
    FAIL() << "mismatched total_steps accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("total_steps"), std::string::npos) << e.what();
  }
}

TEST(AdamW, NoDecayRule) {
  EXPECT_TRUE(is_no_decay_parameter("layer1.0.conv1.bias", zeros({4, 3})));  // by name even if 2-D
  EXPECT_TRUE(is_no_decay_parameter("layer1.0.bn1.weight", zeros({64})));
  EXPECT_TRUE(is_no_decay_parameter("fusion.BN.weight", zeros({8, 8})));
  EXPECT_TRUE(is_no_decay_parameter("head.layernorm.weight", zeros({8, 8})));
  EXPECT_TRUE(is_no_decay_parameter("downsample.1.weight", zeros({64})));  // a BN found by its shape
  EXPECT_FALSE(is_no_decay_parameter("layer1.0.conv1.weight", zeros({64, 64, 3, 3})));
  EXPECT_FALSE(is_no_decay_parameter("fc.weight", zeros({10, 4})));
  EXPECT_FALSE(is_no_decay_parameter("abnormal.weight", zeros({4, 4})));
  EXPECT_TRUE(is_no_decay_parameter("block.norm2.weight", zeros({4, 4})));
  auto groups = make_param_groups({{"a.weight", zeros({2, 2})}, {"a.bias", zeros({2})}}, AdamWOptions{});
  ASSERT_EQ(groups.size(), 2u);
  EXPECT_EQ(groups[0].params.size(), 1u);
  EXPECT_EQ(groups[0].params[0].first, "a.weight");
  EXPECT_EQ(groups[1].params[0].first, "a.bias");
  EXPECT_EQ(groups[1].weight_decay, 0.0);
}

TEST(AdamW, DecayOnlyWhereConfigured) {
  // With a zero gradient Adam's step is 0, so only the decoupled decay moves the parameters.
  Tensor w = full({2, 2}, 1.0), b = full({2}, 1.0);
  w.set_requires_grad(true);
  b.set_requires_grad(true);
  AdamWOptions o;
  o.lr = 0.1;
  o.weight_decay = 0.5;
  AdamW opt({{"l.weight", w}, {"l.bias", b}}, o);
  w.set_grad(zeros({2, 2}));
  b.set_grad(zeros({2}));
  opt.step();
  EXPECT_FLOAT_EQ(w.to_vector<float>()[0], 0.95f);
  EXPECT_FLOAT_EQ(b.to_vector<float>()[0], 1.0f);
}

TEST(AdamW, SkipsParametersWithoutGradAndZeroGradClears) {
  Tensor a = ones({3}), c = ones({3});
  a.set_requires_grad(true);
  c.set_requires_grad(true);
  AdamW opt({{"a", a}, {"c", c}}, AdamWOptions{});
  a.set_grad(ones({3}));
  opt.step();
  EXPECT_NE(opt.state("a"), nullptr);
  EXPECT_EQ(opt.state("c"), nullptr);
  EXPECT_EQ(c.to_vector<float>()[0], 1.0f);
  EXPECT_LT(a.to_vector<float>()[0], 1.0f);
  opt.zero_grad();
  EXPECT_FALSE(a.grad().defined());
}

TEST(AdamW, StateRoundTripContinuesIdentically) {
  Fixture fx;
  auto ps1 = make_params(fx, DType::f32);
  auto ps2 = make_params(fx, DType::f32);
  AdamW o1(ps1, fixture_options());
  OneCycleLR s1(o1, fixture_schedule());
  for (int s = 0; s < 10; ++s) {
    for (auto& [n, p] : ps1) p.set_grad(fx.get(n + ".grad32").select(0, s).contiguous());
    o1.step();
    s1.step();
  }
  // "Checkpoint": copy parameters, round-trip the optimiser state through a safetensors buffer.
  for (size_t i = 0; i < ps1.size(); ++i) copy_into(ps2[i].second, ps1[i].second);
  MetadataMap meta;
  TensorMap st = parse_safetensors(safetensors_bytes(o1.state_tensors(), o1.state_metadata()), "buf", &meta);
  AdamW o2(ps2, fixture_options());
  OneCycleLR s2(o2, fixture_schedule());
  o2.load_state(st, meta);
  s2.load_state(s1.state());
  for (int s = 10; s < 30; ++s) {
    for (auto* ps : {&ps1, &ps2})
      for (auto& [n, p] : *ps) p.set_grad(fx.get(n + ".grad32").select(0, s).contiguous());
    o1.step();
    s1.step();
    o2.step();
    s2.step();
  }
  for (size_t i = 0; i < ps1.size(); ++i)
    EXPECT_EQ(ps1[i].second.to_vector<float>(), ps2[i].second.to_vector<float>()) << ps1[i].first;
  EXPECT_EQ(o2.state("layer.bias")->step, 30);
}

TEST(AdamW, LoadStateErrorsNameTheProblem) {
  Tensor a = ones({3});
  a.set_requires_grad(true);
  AdamW opt({{"a", a}}, AdamWOptions{});
  a.set_grad(ones({3}));
  opt.step();
  TensorMap t = opt.state_tensors();
  MetadataMap m = opt.state_metadata();
  Tensor other = ones({4});
  other.set_requires_grad(true);
  AdamW wrong_shape({{"a", other}}, AdamWOptions{});
  try {
    wrong_shape.load_state(t, m);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("a.exp_avg"), std::string::npos) << e.what();
  }
  Tensor b = ones({3});
  b.set_requires_grad(true);
  AdamW wrong_name({{"b", b}}, AdamWOptions{});
  try {
    wrong_name.load_state(t, m);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("other parameters"), std::string::npos) << e.what();
  }
  EXPECT_THROW(AdamW({{"a", a}, {"a", a}}, AdamWOptions{}), Error);
}

}  // namespace
}  // namespace kg::train

namespace kg::train {
namespace {

TEST(AdamW, StateTensorsHoldStepAndRejectStrangers) {
  Tensor a = ones({2, 2});
  a.set_requires_grad(true);
  AdamW opt({{"a", a}}, AdamWOptions{});
  a.set_grad(ones({2, 2}));
  opt.step();
  opt.step();
  TensorMap t = opt.state_tensors();
  ASSERT_EQ(t.count("a.step"), 1u);
  EXPECT_EQ(t.at("a.step").item<int64_t>(), 2);
  EXPECT_EQ(t.at("a.exp_avg").shape(), (Shape{2, 2}));
  t["ghost.exp_avg"] = zeros({2});
  try {
    opt.load_state(t, opt.state_metadata());
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("'ghost.exp_avg' belongs to no parameter"), std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace kg::train

#include "train/optim_setup.h"

namespace kg::train {
namespace {

TEST(OptimSetup, FollowsTheConfig) {
  model::TrainConfig t;
  t.lr = 0.02;
  t.weight_decay = 0.1;
  Tensor w = zeros({3, 3}), b = zeros({3});
  w.set_requires_grad(true);
  b.set_requires_grad(true);
  OptimizerSetup s = make_optimizer_setup(t, {{"fc.weight", w}, {"fc.bias", b}}, 100);
  ASSERT_TRUE(s.schedule);
  ASSERT_EQ(s.optimizer->groups().size(), 2u);
  EXPECT_EQ(s.optimizer->groups()[0].weight_decay, 0.1);
  EXPECT_EQ(s.optimizer->groups()[1].weight_decay, 0.0);
  EXPECT_NEAR(s.optimizer->groups()[0].lr, 0.02 / 25, 1e-15);  // one-cycle start (torch rounds alike)
  EXPECT_DOUBLE_EQ(s.optimizer->groups()[0].beta1, 0.95);
  s.schedule_step();
  EXPECT_EQ(s.schedule->last_step(), 1);

  t.schedule = "constant";
  t.no_decay_bn_bias = false;
  OptimizerSetup c = make_optimizer_setup(t, {{"fc.weight", w}, {"fc.bias", b}}, 100);
  EXPECT_FALSE(c.schedule);
  EXPECT_EQ(c.optimizer->groups()[0].params.size(), 2u);  // everything decays
  EXPECT_EQ(c.optimizer->groups()[0].lr, 0.02);
  c.schedule_step();  // no-op
  EXPECT_THROW(one_cycle_options(model::TrainConfig{}, 0), Error);
}

TEST(OptimSetup, ObjectEncoderGroupsCycleToTheirOwnLr) {
  model::TrainConfig t;
  t.lr = 0.02;
  t.object_encoder_lr = 0.005;
  std::vector<NamedParameter> params;
  for (const char* n :
       {"seg_head.layers.0.weight", "object_encoder.head.0.conv.weight", "object_encoder.head.0.conv.bias"}) {
    Tensor p = zeros({2, 2});
    if (std::string(n).find("bias") != std::string::npos) p = zeros({2});
    p.set_requires_grad(true);
    params.emplace_back(n, p);
  }
  OptimizerSetup s = make_optimizer_setup(t, params, 100);
  const auto& g = s.optimizer->groups();
  ASSERT_EQ(g.size(), 4u);
  EXPECT_EQ(g[0].name, "decay");
  EXPECT_EQ(g[0].params.size(), 1u);
  EXPECT_EQ(g[2].name, "object_encoder.decay");
  EXPECT_EQ(g[2].params.at(0).first, "object_encoder.head.0.conv.weight");
  EXPECT_EQ(g[3].name, "object_encoder.no_decay");
  EXPECT_NEAR(g[0].lr, 0.02 / 25, 1e-15);  // one-cycle start of each group's own peak
  EXPECT_NEAR(g[2].lr, 0.005 / 25, 1e-15);
  EXPECT_NEAR(s.schedule->lr_at(29, 2), 0.005, 1e-12);  // the peak (step pct_start * total - 1)
  t.object_encoder_lr = -1;
  EXPECT_THROW(make_optimizer(t, params), Error);
}

}  // namespace
}  // namespace kg::train

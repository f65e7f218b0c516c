// Component-level exact resume: a tiny linear "network" trained with the KGpose losses, AdamW and OneCycleLR,
// interrupted after 5 steps (checkpoint directory written, everything rebuilt from it) and resumed, must give
// bit-identical losses and parameters to an uninterrupted 10-step run.
#include <gtest/gtest.h>

#include <atomic>
#include <filesystem>

#include <unistd.h>

#include "core/ops.h"
#include "core/random.h"
#include "model/checkpoint.h"
#include "model/config.h"
#include "train/adamw.h"
#include "train/losses.h"
#include "train/one_cycle.h"

namespace kg::train {
namespace {

namespace fs = std::filesystem;

constexpr int64_t B = 2, F = 6, N = 16, C = 4, K = 3, O = 2, P = 8, kSteps = 10;

struct TinyRun {
  std::vector<NamedParameter> params;
  std::unique_ptr<AdamW> opt;
  std::unique_ptr<OneCycleLR> sched;
  Generator data_rng{0};
  model::Config cfg;

  explicit TinyRun(uint64_t seed) {
    Generator init(seed);
    for (auto [name, rows] : {std::pair{"seg.weight", C}, {"kp.weight", K * 3}, {"t.weight", int64_t(3)}}) {
      Tensor w = randn({rows, F}, init, 0, 0.3);
      w.set_requires_grad(true);
      params.emplace_back(name, w);
    }
    Tensor b = zeros({C});
    b.set_requires_grad(true);
    params.emplace_back("seg.bias", b);
    Tensor r = randn({O, 3, 3}, init);
    r.set_requires_grad(true);
    params.emplace_back("rot.raw", r);
    AdamWOptions o;
    o.lr = cfg.train.lr;
    o.weight_decay = cfg.train.weight_decay;
    opt = std::make_unique<AdamW>(params, o);
    OneCycleOptions so;
    so.max_lr = 0.01;
    so.total_steps = kSteps;
    sched = std::make_unique<OneCycleLR>(*opt, so);
    data_rng = Generator::derive(seed, {99});
  }

  const Tensor& p(const char* name) const {
    for (const auto& np : params)
      if (np.first == name) return np.second;
    throw Error(name);
  }

  double step(int64_t epoch) {
    const Tensor x = randn({B, N, F}, data_rng);  // per-point features
    std::vector<int64_t> lab(B * N);
    for (auto& l : lab) l = static_cast<int64_t>(data_rng.randint(C));
    LossInputs in;
    in.labels = from_vector<int64_t>(lab, {B, N});
    in.seg_logits = linear(x, p("seg.weight"), p("seg.bias")).permute({0, 2, 1});
    in.kp_offsets_pred = linear(x, p("kp.weight")).view({B, N, K, 3}).permute({0, 2, 1, 3});
    in.kp_offsets_target = randn({B, K, N, 3}, data_rng);
    in.t_pred = linear(x, p("t.weight"));
    in.t_target = randn({B, N, 3}, data_rng);
    in.R_pred = p("rot.raw");
    in.R_gt = randn({O, 3, 3}, data_rng);
    in.model_points = randn({O, P, 3}, data_rng, 0, 0.1);
    in.symmetric = {false, true};
    opt->zero_grad();
    LossTerms t = compute_losses(in, loss_weights(cfg.train, epoch));
    t.total.backward();
    opt->step();
    sched->step();
    return t.total.item();
  }

  model::Checkpoint checkpoint(int64_t step) const {
    model::Checkpoint ck;
    for (const auto& [n, t] : params) ck.model[n] = t.detach();
    ck.optimizer = opt->state_tensors();
    ck.optimizer_meta = opt->state_metadata();
    ck.state.step = step;
    ck.state.scheduler = sched->state();
    ck.state.rngs["data"] = data_rng.to_string();
    ck.state.config_yaml = model::config_to_yaml(cfg);
    return ck;
  }

  void restore(const model::Checkpoint& ck) {
    NoGradGuard ng;
    for (auto& [n, t] : params) copy_(t, ck.model.at(n));
    opt->load_state(ck.optimizer, ck.optimizer_meta);
    sched->load_state(ck.state.scheduler);
    data_rng = Generator::from_string(ck.state.rngs.at("data"));
    cfg = model::parse_config(ck.state.config_yaml, "state.json");
  }
};

TEST(Resume, InterruptedEqualsUninterruptedBitForBit) {
  const fs::path dir = fs::temp_directory_path() / ("kg_train_resume_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  std::vector<double> full, resumed;
  TinyRun a(5);
  for (int64_t s = 0; s < kSteps; ++s) full.push_back(a.step(s / 5));
  {
    TinyRun b(5);
    for (int64_t s = 0; s < 5; ++s) resumed.push_back(b.step(s / 5));
    model::CheckpointManager mgr(dir, 1);
    mgr.save(b.checkpoint(5));
  }                // the first process ends
  TinyRun c(123);  // different init and data seed: everything must come from the checkpoint
  auto latest = model::find_latest_checkpoint(dir);
  ASSERT_TRUE(latest.has_value());
  const model::Checkpoint ck = model::load_checkpoint(*latest);
  c.restore(ck);
  for (int64_t s = ck.state.step; s < kSteps; ++s) resumed.push_back(c.step(s / 5));
  ASSERT_EQ(full.size(), resumed.size());
  for (size_t i = 0; i < full.size(); ++i) EXPECT_EQ(full[i], resumed[i]) << "step " << i;
  for (size_t i = 0; i < a.params.size(); ++i)
    EXPECT_EQ(a.params[i].second.to_vector<float>(), c.params[i].second.to_vector<float>())
        << a.params[i].first;
  EXPECT_LT(full.back(), full.front());  // and it learned something
  std::error_code ec;
  fs::remove_all(dir, ec);
}

}  // namespace
}  // namespace kg::train

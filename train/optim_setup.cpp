// Optimiser and schedule from the config (see optim_setup.h).
#include "train/optim_setup.h"

#include <string>

#include "core/check.h"

namespace kg::train {

AdamWOptions adamw_options(const model::TrainConfig& t) {
  AdamWOptions o;
  o.lr = t.lr;
  o.beta1 = t.beta1;
  o.beta2 = t.beta2;
  o.eps = t.eps;
  o.weight_decay = t.weight_decay;
  return o;
}

namespace {

bool in_object_encoder(const std::string& name) { return name.rfind("object_encoder.", 0) == 0; }

}  // namespace

std::unique_ptr<AdamW> make_optimizer(const model::TrainConfig& t,
                                      const std::vector<NamedParameter>& params) {
  KG_CHECK(t.optimizer == "adamw", "train.optimizer: only adamw is implemented, got '", t.optimizer, "'");
  KG_CHECK(t.object_encoder_lr >= 0, "train.object_encoder_lr must be >= 0 (0: train.lr), got ",
           t.object_encoder_lr);
  if (t.object_encoder_lr <= 0)
    return std::make_unique<AdamW>(make_param_groups(params, adamw_options(t), t.no_decay_bn_bias));
  // The object encoder's parameters in groups of their own ("object_encoder.decay" / ".no_decay") at their
  // lr.
  std::vector<NamedParameter> rest, encoder;
  for (const NamedParameter& np : params) (in_object_encoder(np.first) ? encoder : rest).push_back(np);
  std::vector<ParamGroup> groups = make_param_groups(rest, adamw_options(t), t.no_decay_bn_bias);
  AdamWOptions eo = adamw_options(t);
  eo.lr = t.object_encoder_lr;
  for (ParamGroup& g : make_param_groups(encoder, eo, t.no_decay_bn_bias)) {
    g.name = "object_encoder." + g.name;
    groups.push_back(std::move(g));
  }
  return std::make_unique<AdamW>(std::move(groups));
}

std::optional<OneCycleOptions> one_cycle_options(const model::TrainConfig& t, int64_t total_steps) {
  KG_CHECK(total_steps >= 1, "one-cycle schedule: total_steps must be >= 1, got ", total_steps);
  if (t.schedule == "constant") return std::nullopt;
  KG_CHECK(t.schedule == "one_cycle", "train.schedule: expected one_cycle or constant, got '", t.schedule,
           "'");
  OneCycleOptions o;
  o.max_lr = t.lr;
  o.total_steps = total_steps;
  o.pct_start = t.pct_start;
  o.anneal_strategy = t.anneal_strategy;
  o.cycle_momentum = t.cycle_momentum;
  o.base_momentum = t.base_momentum;
  o.max_momentum = t.max_momentum;
  o.div_factor = t.div_factor;
  o.final_div_factor = t.final_div_factor;
  return o;
}

OptimizerSetup make_optimizer_setup(const model::TrainConfig& t, const std::vector<NamedParameter>& params,
                                    int64_t total_steps) {
  OptimizerSetup s;
  s.optimizer = make_optimizer(t, params);
  if (auto o = one_cycle_options(t, total_steps)) {
    // Each group cycles up to its own lr (the object encoder's groups to train.object_encoder_lr).
    for (const ParamGroup& g : s.optimizer->groups()) o->max_lrs.push_back(g.lr);
    s.schedule = std::make_unique<OneCycleLR>(*s.optimizer, *o);
  }
  return s;
}

}  // namespace kg::train

// Builds the optimiser and LR schedule a TrainConfig describes (what kgpose_train uses).
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <vector>

#include "model/config.h"
#include "train/adamw.h"
#include "train/one_cycle.h"

namespace kg::train {

/// lr, betas, eps and weight decay of the config.
AdamWOptions adamw_options(const model::TrainConfig& t);

/// AdamW over `params` (nn::Module::named_parameters()): the groups "decay" / "no_decay" by
/// is_no_decay_parameter() when t.no_decay_bn_bias, else every parameter decays. With t.object_encoder_lr > 0
/// the parameters under "object_encoder." form the groups "object_encoder.decay" / "object_encoder.no_decay"
/// after those, at that lr. Throws as AdamW, or on a negative object_encoder_lr.
std::unique_ptr<AdamW> make_optimizer(const model::TrainConfig& t, const std::vector<NamedParameter>& params);

/// The one-cycle options for a run of total_steps optimiser steps (epochs * steps per epoch), or nullopt for
/// schedule "constant" (the lr stays t.lr and beta1 t.beta1). Throws kg::Error when total_steps < 1.
std::optional<OneCycleOptions> one_cycle_options(const model::TrainConfig& t, int64_t total_steps);

/// make_optimizer + (for one_cycle) a schedule attached to it, each group cycling up to its own lr; the
/// schedule may be null (constant lr).
struct OptimizerSetup {
  std::unique_ptr<AdamW> optimizer;
  std::unique_ptr<OneCycleLR> schedule;
  /// schedule->step() when there is a schedule.
  void schedule_step() {
    if (schedule) schedule->step();
  }
};
OptimizerSetup make_optimizer_setup(const model::TrainConfig& t, const std::vector<NamedParameter>& params,
                                    int64_t total_steps);

}  // namespace kg::train

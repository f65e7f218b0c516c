// OneCycleLR with torch.optim.lr_scheduler.OneCycleLR semantics (Smith & Topin's 1cycle policy).
//
// Per group: initial_lr = max_lr / div_factor, min_lr = initial_lr / final_div_factor. Two phases (three with
// three_phase) over steps 0 .. total_steps - 1:
//   phase 1: step 0 .. pct_start * total_steps - 1       lr initial_lr -> max_lr,  beta1 max_momentum ->
//   base_momentum phase 2: .. total_steps - 1                           lr max_lr -> min_lr,      beta1
//   base_momentum -> max_momentum
// (three_phase: max_lr -> initial_lr until 2 * pct_start * total_steps - 2, then initial_lr -> min_lr with
// beta1 held at max_momentum), each annealed by cos (end + (start - end) / 2 * (cos(pi * pct) + 1)) or
// linearly, with pct = (step - phase_start) / (phase_end - phase_start) exactly as torch (phase ends are
// fractional). Like torch, constructing the schedule sets every group to step 0's lr (and beta1 when
// cycle_momentum), and step() after each optimizer step advances by one. Stepping past total_steps throws.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "train/optimizer.h"

namespace kg::train {

struct OneCycleOptions {
  double max_lr = 1e-3;
  std::vector<double> max_lrs;  // per group; overrides max_lr when non-empty (one value per group)
  int64_t total_steps = 0;
  double pct_start = 0.3;
  std::string anneal_strategy = "cos";  // "cos" or "linear"
  bool cycle_momentum = true;           // cycles the groups' beta1
  double base_momentum = 0.85;
  double max_momentum = 0.95;
  double div_factor = 25.0;
  double final_div_factor = 1e4;
  bool three_phase = false;
};

class OneCycleLR {
 public:
  /// Throws kg::Error on total_steps < 1, pct_start outside [0, 1], an unknown anneal strategy, non-positive
  /// factors or a max_lrs list whose length differs from the number of groups.
  OneCycleLR(Optimizer& optimizer, const OneCycleOptions& opt);

  /// Advances one step and writes the new lr (and beta1) into the optimizer's groups.
  void step();
  /// Steps taken since construction (torch's last_epoch): the lr in the groups now is lr_at(last_step()).
  int64_t last_step() const { return last_step_; }
  /// The schedule's lr / beta1 of group g at step s (pure; 0 <= s <= total_steps).
  double lr_at(int64_t s, size_t g = 0) const;
  double momentum_at(int64_t s, size_t g = 0) const;
  const OneCycleOptions& options() const { return opt_; }

  /// {"type": "one_cycle", "last_step": k, "total_steps": ..., and every option} for state.json.
  nlohmann::json state() const;
  /// Restores last_step and re-applies the schedule's lr / beta1 to the groups. Throws kg::Error naming the
  /// field when the saved options differ from this schedule's (a resumed run must keep its schedule).
  void load_state(const nlohmann::json& state);

 private:
  struct Phase {
    double end_step;
    int start_lr, end_lr, start_m, end_m;  // 0 = initial, 1 = max, 2 = min; momenta: 0 = max, 1 = base
  };
  void apply();
  double anneal(double start, double end, double pct) const;
  const Phase* phase_for(int64_t s, double* pct) const;

  Optimizer& optimizer_;
  OneCycleOptions opt_;
  std::vector<double> max_lrs_;
  std::vector<Phase> phases_;
  int64_t last_step_ = 0;
};

}  // namespace kg::train

// OneCycleLR (see one_cycle.h); follows torch 1.13's lr_scheduler.OneCycleLR.get_lr line by line.
#include "train/one_cycle.h"

#include <cmath>
#include <numbers>

#include "core/check.h"

namespace kg::train {

OneCycleLR::OneCycleLR(Optimizer& optimizer, const OneCycleOptions& opt) : optimizer_(optimizer), opt_(opt) {
  KG_CHECK(opt.total_steps >= 1, "OneCycleLR: total_steps must be a positive integer, got ", opt.total_steps);
  KG_CHECK(opt.pct_start >= 0 && opt.pct_start <= 1, "OneCycleLR: pct_start must be in [0, 1], got ",
           opt.pct_start);
  KG_CHECK(opt.anneal_strategy == "cos" || opt.anneal_strategy == "linear",
           "OneCycleLR: anneal_strategy must be 'cos' or 'linear', got '", opt.anneal_strategy, "'");
  KG_CHECK(opt.div_factor > 0 && opt.final_div_factor > 0,
           "OneCycleLR: div_factor and final_div_factor must be > 0");
  const size_t ng = optimizer.groups().size();
  if (opt.max_lrs.empty()) {
    KG_CHECK(opt.max_lr > 0, "OneCycleLR: max_lr must be > 0, got ", opt.max_lr);
    max_lrs_.assign(ng, opt.max_lr);
  } else {
    KG_CHECK(opt.max_lrs.size() == ng, "OneCycleLR: expected ", ng, " values for max_lrs, got ",
             opt.max_lrs.size());
    max_lrs_ = opt.max_lrs;
  }
  const double T = static_cast<double>(opt.total_steps);
  if (opt.three_phase) {
    phases_ = {
        {opt.pct_start * T - 1, 0, 1, 0, 1}, {2 * opt.pct_start * T - 2, 1, 0, 1, 0}, {T - 1, 0, 2, 0, 0}};
  } else {
    phases_ = {{opt.pct_start * T - 1, 0, 1, 0, 1}, {T - 1, 1, 2, 1, 0}};
  }
  last_step_ = 0;
  apply();
}

double OneCycleLR::anneal(double start, double end, double pct) const {
  if (opt_.anneal_strategy == "cos") {
    const double cos_out = std::cos(std::numbers::pi * pct) + 1;
    return end + (start - end) / 2.0 * cos_out;
  }
  return (end - start) * pct + start;
}

const OneCycleLR::Phase* OneCycleLR::phase_for(int64_t s, double* pct) const {
  KG_CHECK(s >= 0 && s <= opt_.total_steps, "OneCycleLR: tried to step ", s + 1, " times; total_steps is ",
           opt_.total_steps);
  double start_step = 0;
  const double step = static_cast<double>(s);
  for (size_t i = 0; i < phases_.size(); ++i) {
    const Phase& ph = phases_[i];
    if (step <= ph.end_step || i + 1 == phases_.size()) {
      // torch divides by (end - start) even when it is 0 (Python raises then); guard to keep a clear error.
      KG_CHECK(ph.end_step != start_step, "OneCycleLR: phase ", i, " is empty (total_steps ",
               opt_.total_steps, ", pct_start ", opt_.pct_start, ")");
      *pct = (step - start_step) / (ph.end_step - start_step);
      return &ph;
    }
    start_step = ph.end_step;
  }
  return nullptr;  // unreachable
}

double OneCycleLR::lr_at(int64_t s, size_t g) const {
  KG_CHECK(g < max_lrs_.size(), "OneCycleLR: no group ", g);
  double pct = 0;
  const Phase* ph = phase_for(s, &pct);
  const double initial = max_lrs_[g] / opt_.div_factor;
  const double lrs[3] = {initial, max_lrs_[g], initial / opt_.final_div_factor};
  return anneal(lrs[ph->start_lr], lrs[ph->end_lr], pct);
}

double OneCycleLR::momentum_at(int64_t s, size_t g) const {
  KG_CHECK(g < max_lrs_.size(), "OneCycleLR: no group ", g);
  double pct = 0;
  const Phase* ph = phase_for(s, &pct);
  const double ms[2] = {opt_.max_momentum, opt_.base_momentum};
  return anneal(ms[ph->start_m], ms[ph->end_m], pct);
}

void OneCycleLR::apply() {
  std::vector<ParamGroup>& groups = optimizer_.groups();
  for (size_t g = 0; g < groups.size(); ++g) {
    groups[g].lr = lr_at(last_step_, g);
    if (opt_.cycle_momentum) groups[g].beta1 = momentum_at(last_step_, g);
  }
}

void OneCycleLR::step() {
  KG_CHECK(last_step_ + 1 <= opt_.total_steps, "OneCycleLR: tried to step ", last_step_ + 2,
           " times; total_steps is ", opt_.total_steps);
  ++last_step_;
  apply();
}

nlohmann::json OneCycleLR::state() const {
  return {{"type", "one_cycle"},
          {"last_step", last_step_},
          {"total_steps", opt_.total_steps},
          {"max_lrs", max_lrs_},
          {"pct_start", opt_.pct_start},
          {"anneal_strategy", opt_.anneal_strategy},
          {"cycle_momentum", opt_.cycle_momentum},
          {"base_momentum", opt_.base_momentum},
          {"max_momentum", opt_.max_momentum},
          {"div_factor", opt_.div_factor},
          {"final_div_factor", opt_.final_div_factor},
          {"three_phase", opt_.three_phase}};
}

void OneCycleLR::load_state(const nlohmann::json& st) {
  KG_CHECK(st.is_object() && st.value("type", std::string()) == "one_cycle",
           "scheduler state: expected an object with type 'one_cycle', got ", st.dump());
  const nlohmann::json mine = state();
  for (const auto& [key, value] : mine.items()) {
    if (key == "last_step") continue;
    KG_CHECK(st.contains(key), "scheduler state: missing '", key, "'");
    KG_CHECK(st[key] == value, "scheduler state: '", key, "' is ", st[key].dump(), " in the checkpoint but ",
             value.dump(), " in this run (a resumed run must keep its schedule)");
  }
  KG_CHECK(st.contains("last_step") && st["last_step"].is_number_integer(),
           "scheduler state: missing 'last_step'");
  const int64_t k = st["last_step"].get<int64_t>();
  KG_CHECK(k >= 0 && k <= opt_.total_steps, "scheduler state: last_step ", k, " outside [0, ",
           opt_.total_steps, "]");
  last_step_ = k;
  apply();
}

}  // namespace kg::train

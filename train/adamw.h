// AdamW with torch.optim.AdamW semantics (amsgrad off, maximize off): per step and parameter p with grad g,
//   step += 1
//   p  *= 1 - lr * weight_decay                       (decoupled decay, before the moments)
//   m   = beta1 * m + (1 - beta1) * g
//   v   = beta2 * v + (1 - beta2) * g * g
//   p  -= lr / (1 - beta1^step) * m / (sqrt(v) / sqrt(1 - beta2^step) + eps)
// Scalars are computed in double as torch does in Python; the element loop runs in the parameter's dtype
// (f32 or f64) in one pass per parameter (parallel over elements), with torch's operation order.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "train/optimizer.h"

namespace kg::train {

struct AdamWOptions {
  double lr = 1e-3;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
  double weight_decay = 1e-2;  // torch's default
};

/// The default "no weight decay" rule: true for parameters that are biases or normalisation parameters,
/// decided from the name and the shape:
///   - the last name component is "bias" (conv/linear/BN biases), or
///   - the tensor has at most one dimension (BatchNorm/LayerNorm weights and biases, PReLU slopes,
///     any per-channel vector), or
///   - a module component of the name starts with "bn" or "norm", or ends with "norm" optionally followed by
///     digits (case-insensitive), e.g. "bn1.weight", "layer1.0.bn2.weight", "fusion.layernorm.weight",
///     "block.norm2.weight"; "abnormal.weight" is not matched.
/// Everything else (conv and linear weights, >= 2-D) decays.
bool is_no_decay_parameter(const std::string& name, const Tensor& param);

/// Splits parameters into the groups "decay" (opt.weight_decay) and "no_decay" (0) by the rule above, keeping
/// the input order inside each group; both groups always exist (possibly empty) so the group layout of a
/// checkpoint does not depend on the model. With apply_rule = false everything goes to "decay".
std::vector<ParamGroup> make_param_groups(const std::vector<NamedParameter>& params, const AdamWOptions& opt,
                                          bool apply_rule = true);

class AdamW : public Optimizer {
 public:
  /// Groups as given (each keeps its own lr / weight_decay / betas / eps). Throws kg::Error on duplicate
  /// names, undefined, non-leaf, non-contiguous or non-float parameters, or negative hyper-parameters.
  explicit AdamW(std::vector<ParamGroup> groups);
  /// make_param_groups(params, opt) (the default no-decay rule).
  AdamW(const std::vector<NamedParameter>& params, const AdamWOptions& opt);

  void step() override;

  /// Per-parameter state, created at the parameter's first step (as torch). step is the count of updates
  /// applied to this parameter.
  struct State {
    int64_t step = 0;
    Tensor exp_avg, exp_avg_sq;  // the parameter's shape and dtype
  };
  /// The state of a parameter by name (nullptr before its first step or for an unknown name).
  const State* state(const std::string& name) const;

  /// Tensors "<name>.exp_avg", "<name>.exp_avg_sq" (the parameter's shape and dtype) and "<name>.step" (0-d
  /// i64) for every parameter with state; metadata "optimizer" = "adamw", "groups" and
  /// "group.<i>.{name,lr,weight_decay,beta1,beta2,eps,params}" (params = comma-separated names). Doubles are
  /// written with 17 significant digits so a reload is bit-exact.
  TensorMap state_tensors() const override;
  MetadataMap state_metadata() const override;
  /// Restores the state and the groups' hyper-parameters. The group names and the parameter names in each
  /// group must equal the current ones.
  void load_state(const TensorMap& tensors, const MetadataMap& metadata) override;

 private:
  std::map<std::string, State> state_;
};

}  // namespace kg::train

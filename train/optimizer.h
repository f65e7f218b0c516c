// Optimizer: the interface the trainer and the LR schedule see. Parameters come as (dotted name, Tensor)
// pairs (nn::Module::named_parameters() order), grouped into ParamGroups with their own hyper-parameters, as
// torch.optim param groups.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "core/serialize.h"
#include "core/tensor.h"

namespace kg::train {

/// A parameter and its dotted name ("layer1.0.bn1.weight").
using NamedParameter = std::pair<std::string, Tensor>;

/// One param group: torch.optim's dict of params plus per-group hyper-parameters. beta1 is what OneCycleLR
/// cycles (torch's group['betas'][0]). Names must be unique across all groups of an optimizer.
struct ParamGroup {
  std::string name;  // "decay" / "no_decay" for the default split; any label otherwise
  std::vector<NamedParameter> params;
  double lr = 1e-3;
  double weight_decay = 0.0;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
};

class Optimizer {
 public:
  virtual ~Optimizer() = default;

  /// One update of every parameter that has a gradient (parameters whose grad is undefined are skipped, as in
  /// torch). Runs without recording autograd.
  virtual void step() = 0;

  /// Drops every parameter's gradient (torch's zero_grad(set_to_none=True)).
  void zero_grad();

  std::vector<ParamGroup>& groups() { return groups_; }
  const std::vector<ParamGroup>& groups() const { return groups_; }

  /// Optimiser state as tensors (per-parameter buffers) and strings (step counts, group hyper-parameters),
  /// for optimizer.safetensors in a checkpoint. load_state() throws kg::Error naming the parameter or key
  /// when the state does not fit the parameters (missing/extra names, wrong shapes or dtypes, other group
  /// layout).
  virtual TensorMap state_tensors() const = 0;
  virtual MetadataMap state_metadata() const = 0;
  virtual void load_state(const TensorMap& tensors, const MetadataMap& metadata) = 0;

 protected:
  explicit Optimizer(std::vector<ParamGroup> groups);
  std::vector<ParamGroup> groups_;
};

}  // namespace kg::train

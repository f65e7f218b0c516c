// BatchNorm layers over the batch_norm op.
#include "nn/batch_norm.h"

#include <functional>

#include "core/ops.h"

namespace kg::nn {
namespace {

// Every BatchNorm of `m` (itself and its descendants), depth first.
void for_each_batch_norm(Module& m, const std::function<void(BatchNormBase&)>& fn) {
  if (auto* bn = dynamic_cast<BatchNormBase*>(&m)) fn(*bn);
  for (const auto& [name, child] : m.named_children()) for_each_batch_norm(*child, fn);
}

}  // namespace

Tensor BatchNormHooks::batch_norm(const Tensor& x, const Tensor& weight, const Tensor& bias,
                                  const Tensor& running_mean, const Tensor& running_var, bool training,
                                  double own_momentum, double eps) const {
  const double m = momentum(own_momentum);
  if (synchronises(training))
    return sync_batch_norm(x, weight, bias, running_mean, running_var, m, eps, reducer);
  return kg::batch_norm(x, weight, bias, running_mean, running_var, training, m, eps);
}

int64_t set_batch_norm_stat_reducer(Module& net, const std::shared_ptr<StatReducer>& reducer) {
  int64_t n = 0;
  for_each_batch_norm(net, [&](BatchNormBase& bn) {
    bn.hooks().reducer = reducer;
    ++n;
  });
  return n;
}

int64_t set_batch_norm_momentum_override(Module& net, double momentum) {
  int64_t n = 0;
  for_each_batch_norm(net, [&](BatchNormBase& bn) {
    bn.hooks().momentum_override = momentum;
    ++n;
  });
  return n;
}

BatchNormStatReducerScope::BatchNormStatReducerScope(Module& net, std::shared_ptr<StatReducer> reducer) {
  for_each_batch_norm(net, [&](BatchNormBase& bn) {
    prev_.emplace_back(&bn, bn.hooks().reducer);
    bn.hooks().reducer = reducer;
  });
}

BatchNormStatReducerScope::~BatchNormStatReducerScope() {
  for (auto& [bn, r] : prev_) bn->hooks().reducer = std::move(r);
}

BatchNormBase::BatchNormBase(const Options& o, int64_t min_dim, int64_t max_dim, const char* name)
    : opt_(o), min_dim_(min_dim), max_dim_(max_dim), name_(name) {
  KG_CHECK(o.num_features >= 1, name, ": num_features must be >= 1, got ", o.num_features);
  const int64_t C = o.num_features;
  if (o.affine) {
    weight = register_parameter("weight", ones({C}));
    bias = register_parameter("bias", zeros({C}));
  }
  if (o.track_running_stats) {
    running_mean = register_buffer("running_mean", zeros({C}));
    running_var = register_buffer("running_var", ones({C}));
    num_batches_tracked = register_buffer("num_batches_tracked", zeros({}, DType::i64));
  }
}

Tensor BatchNormBase::forward(const Tensor& x) const {
  KG_CHECK(x.dim() >= min_dim_ && x.dim() <= max_dim_ && x.size(1) == opt_.num_features, name_, ": expected ",
           min_dim_ == max_dim_ ? "(B, C, H, W)" : "(B, C) or (B, C, N)", " with C = ", opt_.num_features,
           ", got ", shape_str(x.shape()));
  const bool use_batch_stats = is_training() || !opt_.track_running_stats;
  if (is_training() && opt_.track_running_stats) num_batches_tracked.data<int64_t>()[0] += 1;
  const double momentum = hooks_.momentum(opt_.momentum);
  if (hooks_.synchronises(is_training()))
    return sync_batch_norm(x, weight, bias, running_mean, running_var, momentum, opt_.eps, hooks_.reducer);
  // running_mean/var are undefined when not tracked; batch_norm then only uses the batch statistics.
  return batch_norm(x, weight, bias, running_mean, running_var, use_batch_stats, momentum, opt_.eps);
}

}  // namespace kg::nn

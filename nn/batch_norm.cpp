// BatchNorm layers over the batch_norm op.
#include "nn/batch_norm.h"

#include <mutex>

#include "core/ops.h"

namespace kg::nn {
namespace {
std::mutex g_reducer_mutex;
std::shared_ptr<StatReducer> g_reducer;  // guarded by g_reducer_mutex
}  // namespace

void set_batch_norm_stat_reducer(std::shared_ptr<StatReducer> reducer) {
  std::lock_guard<std::mutex> lock(g_reducer_mutex);
  g_reducer = std::move(reducer);
}

std::shared_ptr<StatReducer> batch_norm_stat_reducer() {
  std::lock_guard<std::mutex> lock(g_reducer_mutex);
  return g_reducer;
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
  if (is_training()) {
    if (std::shared_ptr<StatReducer> reducer = batch_norm_stat_reducer())
      return sync_batch_norm(x, weight, bias, running_mean, running_var, opt_.momentum, opt_.eps, reducer);
  }
  // running_mean/var are undefined when not tracked; batch_norm then only uses the batch statistics.
  return batch_norm(x, weight, bias, running_mean, running_var, use_batch_stats, opt_.momentum, opt_.eps);
}

Tensor batch_norm_with_hook(const Tensor& x, const Tensor& weight, const Tensor& bias,
                            const Tensor& running_mean, const Tensor& running_var, bool training, double momentum,
                            double eps) {
  if (training) {
    if (std::shared_ptr<StatReducer> reducer = batch_norm_stat_reducer())
      return sync_batch_norm(x, weight, bias, running_mean, running_var, momentum, eps, reducer);
  }
  return batch_norm(x, weight, bias, running_mean, running_var, training, momentum, eps);
}

}  // namespace kg::nn

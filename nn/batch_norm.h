// BatchNorm1d / BatchNorm2d (torch.nn semantics): affine weight/bias, running stats as buffers.
#pragma once

#include <cstdint>
#include <memory>
#include <utility>
#include <vector>

#include "core/ops/sync_norm.h"
#include "nn/sequential.h"

namespace kg::nn {

class Module;

/// How one batch norm runs beyond its own options, set layer by layer by a walk over a network (as PyTorch's
/// convert_sync_batchnorm does): no process-wide state.
struct BatchNormHooks {
  /// Set: training mode synchronises the statistics over the reducer's process group (sync_batch_norm).
  std::shared_ptr<StatReducer> reducer;
  /// >= 0: replaces the layer's momentum (precise-BN recalibration sets 1 / (k + 1) for batch k).
  double momentum_override = -1.0;

  double momentum(double own) const { return momentum_override >= 0 ? momentum_override : own; }
  bool synchronises(bool training) const { return training && reducer != nullptr; }
  /// kg::batch_norm with the overridden momentum, or sync_batch_norm (same arguments) when synchronising.
  Tensor batch_norm(const Tensor& x, const Tensor& weight, const Tensor& bias, const Tensor& running_mean,
                    const Tensor& running_var, bool training, double momentum = 0.1, double eps = 1e-5) const;
};

/// Shared implementation; use BatchNorm1d or BatchNorm2d.
/// Parameters "weight" (ones) and "bias" (zeros) when affine; buffers "running_mean" (zeros), "running_var"
/// (ones) and "num_batches_tracked" (i64 0-d) when track_running_stats — the keys of PyTorch's state_dict.
/// Training mode normalises with batch statistics and updates the running ones in place,
/// running = (1 - momentum) running + momentum batch (PyTorch's convention: momentum 0.1 by default;
/// RandLA-Net as ported by FFB6D uses 0.99), with the unbiased variance; eval mode uses the running
/// statistics.
/// Each layer carries its BatchNormHooks (below): with a stat reducer set (set_batch_norm_stat_reducer over
/// the network, done by data-parallel training with synchronised BatchNorm), training mode calls
/// sync_batch_norm instead, so the batch statistics and the two gradient sums cover the batches of every
/// process; eval mode never synchronises. Blocks that call the ops themselves (attention, EdgeConv) own a
/// BatchNorm child for its tensors and pass its hooks along, so one walk over the network reaches every batch
/// norm.
class BatchNormBase : public UnaryModule {
 public:
  struct Options {
    int64_t num_features = 1;
    double eps = 1e-5;
    double momentum = 0.1;
    bool affine = true;
    bool track_running_stats = true;
  };
  Tensor forward(const Tensor& x) const override;
  const Options& options() const { return opt_; }
  /// The reducer and momentum override of this layer (set_batch_norm_stat_reducer,
  /// set_batch_norm_momentum_override; none by default).
  const BatchNormHooks& hooks() const { return hooks_; }
  BatchNormHooks& hooks() { return hooks_; }

  Tensor weight, bias, running_mean, running_var, num_batches_tracked;

 protected:
  BatchNormBase(const Options& opt, int64_t min_dim, int64_t max_dim, const char* name);

 private:
  Options opt_;
  BatchNormHooks hooks_;
  int64_t min_dim_, max_dim_;
  const char* name_;
};

/// x: (B, C) or (B, C, N).
class BatchNorm1d : public BatchNormBase {
 public:
  explicit BatchNorm1d(const Options& opt) : BatchNormBase(opt, 2, 3, "BatchNorm1d") {}
};

/// x: (B, C, H, W).
class BatchNorm2d : public BatchNormBase {
 public:
  explicit BatchNorm2d(const Options& opt) : BatchNormBase(opt, 4, 4, "BatchNorm2d") {}
};

/// Sets `reducer` on every batch norm of `net` (itself and its descendants); nullptr restores per-process
/// statistics. Every process of a group must set one (collectives must match). Returns the number of layers.
int64_t set_batch_norm_stat_reducer(Module& net, const std::shared_ptr<StatReducer>& reducer);
/// Sets the momentum override of every batch norm of `net` (< 0 clears it). Returns the number of layers.
int64_t set_batch_norm_momentum_override(Module& net, double momentum);

/// Sets `reducer` on every batch norm of `net` for its lifetime and restores each layer's previous reducer.
class BatchNormStatReducerScope {
 public:
  BatchNormStatReducerScope(Module& net, std::shared_ptr<StatReducer> reducer);
  ~BatchNormStatReducerScope();
  BatchNormStatReducerScope(const BatchNormStatReducerScope&) = delete;
  BatchNormStatReducerScope& operator=(const BatchNormStatReducerScope&) = delete;

 private:
  std::vector<std::pair<BatchNormBase*, std::shared_ptr<StatReducer>>> prev_;
};

}  // namespace kg::nn

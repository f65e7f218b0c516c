// BatchNorm1d / BatchNorm2d (torch.nn semantics): affine weight/bias, running stats as buffers.
#pragma once

#include <cstdint>
#include <memory>

#include "core/ops/sync_norm.h"
#include "nn/sequential.h"

namespace kg::nn {

/// Shared implementation; use BatchNorm1d or BatchNorm2d.
/// Parameters "weight" (ones) and "bias" (zeros) when affine; buffers "running_mean" (zeros), "running_var"
/// (ones) and "num_batches_tracked" (i64 0-d) when track_running_stats — the keys of PyTorch's state_dict.
/// Training mode normalises with batch statistics and updates the running ones in place,
/// running = (1 - momentum) running + momentum batch (PyTorch's convention: momentum 0.1 by default;
/// RandLA-Net as ported by FFB6D uses 0.99), with the unbiased variance; eval mode uses the running
/// statistics.
/// When a process-wide stat reducer is installed (set_batch_norm_stat_reducer, done by data-parallel
/// training with synchronised BatchNorm), training mode calls sync_batch_norm instead, so the batch
/// statistics and the two gradient sums cover the batches of every process. Eval mode never synchronises.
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

  Tensor weight, bias, running_mean, running_var, num_batches_tracked;

 protected:
  BatchNormBase(const Options& opt, int64_t min_dim, int64_t max_dim, const char* name);

 private:
  Options opt_;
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

/// The process-wide stat reducer that makes every BatchNorm layer in training mode synchronise (nullptr,
/// the default, keeps the plain per-process batch_norm bit for bit). Set it before training starts, from the
/// thread that runs forward; every process must install one (collectives must match). Thread-safe.
/// This is the one piece of process-wide state besides grad mode and the kernel table: a distributed run
/// is a property of the process, and passing a reducer through every network constructor would touch
/// every module that owns a BatchNorm.
void set_batch_norm_stat_reducer(std::shared_ptr<StatReducer> reducer);
std::shared_ptr<StatReducer> batch_norm_stat_reducer();

/// kg::batch_norm for code that calls the op directly (attention and graph-embedding blocks): in training
/// with a stat reducer installed it runs sync_batch_norm (same arguments), otherwise batch_norm unchanged.
Tensor batch_norm_with_hook(const Tensor& x, const Tensor& weight, const Tensor& bias,
                            const Tensor& running_mean, const Tensor& running_var, bool training,
                            double momentum = 0.1, double eps = 1e-5);

/// Installs `reducer` for its lifetime and restores the previous one afterwards.
class BatchNormStatReducerScope {
 public:
  explicit BatchNormStatReducerScope(std::shared_ptr<StatReducer> reducer)
      : prev_(batch_norm_stat_reducer()) {
    set_batch_norm_stat_reducer(std::move(reducer));
  }
  ~BatchNormStatReducerScope() { set_batch_norm_stat_reducer(std::move(prev_)); }
  BatchNormStatReducerScope(const BatchNormStatReducerScope&) = delete;
  BatchNormStatReducerScope& operator=(const BatchNormStatReducerScope&) = delete;

 private:
  std::shared_ptr<StatReducer> prev_;
};

}  // namespace kg::nn

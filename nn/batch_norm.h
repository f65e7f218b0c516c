// BatchNorm1d / BatchNorm2d (torch.nn semantics): affine weight/bias, running stats as buffers.
#pragma once

#include <cstdint>

#include "nn/sequential.h"

namespace kg::nn {

/// Shared implementation; use BatchNorm1d or BatchNorm2d.
/// Parameters "weight" (ones) and "bias" (zeros) when affine; buffers "running_mean" (zeros), "running_var"
/// (ones) and "num_batches_tracked" (i64 0-d) when track_running_stats — the keys of PyTorch's state_dict.
/// Training mode normalises with batch statistics and updates the running ones in place,
/// running = (1 - momentum) running + momentum batch (PyTorch's convention: momentum 0.1 by default;
/// RandLA-Net as ported by FFB6D uses 0.99), with the unbiased variance; eval mode uses the running
/// statistics.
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

}  // namespace kg::nn

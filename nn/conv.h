// Convolution layers: Conv1d (pointwise, for (B, C, N) point features) and Conv2d (NCHW), PyTorch's names,
// shapes and default initialisation. 1x1 convolutions run as one GEMM per batch element (conv1d_1x1).
#pragma once

#include <cstdint>

#include "core/random.h"
#include "nn/sequential.h"

namespace kg::nn {

/// y[b, o, l...] = sum_c w[o, c] x[b, c, l...] + bias[o]: a 1x1 convolution over any trailing dims.
/// x: (B, C, ...) with at least 2 dims; weight: (O, C, 1, ...) (any number of trailing 1s); bias: (O) or
/// undefined
/// -> (B, O, ...). Differentiable in all three (conv1d_1x1 on a (B, C, L) view). Throws kg::Error naming both
/// shapes when C differs.
Tensor pointwise_conv(const Tensor& x, const Tensor& weight, const Tensor& bias);

/// torch.nn.Conv1d restricted to kernel 1 (the only size KGpose uses on points); weight (out, in, 1).
class Conv1d : public UnaryModule {
 public:
  struct Options {
    int64_t in = 1, out = 1;
    int64_t kernel = 1;  // must be 1
    bool bias = true;
  };
  /// PyTorch's default init: weight ~ kaiming_uniform(a = sqrt(5)), bias ~ U(+-1/sqrt(in)). Throws unless
  /// kernel == 1.
  Conv1d(const Options& opt, Generator& gen);
  /// x: (B, in, N) -> (B, out, N).
  Tensor forward(const Tensor& x) const override;
  const Options& options() const { return opt_; }
  Tensor weight, bias;

 private:
  Options opt_;
};

/// torch.nn.Conv2d (groups = 1, zero padding); weight (out, in, k, k).
class Conv2d : public UnaryModule {
 public:
  struct Options {
    int64_t in = 1, out = 1, kernel = 1;
    int64_t stride = 1, padding = 0, dilation = 1;
    bool bias = true;
  };
  Conv2d(const Options& opt, Generator& gen);
  /// x: (B, in, H, W) -> (B, out, OH, OW), OH = (H + 2 padding - dilation (kernel - 1) - 1) / stride + 1.
  /// Throws kg::Error on a channel mismatch or an empty output.
  Tensor forward(const Tensor& x) const override;
  const Options& options() const { return opt_; }
  Tensor weight, bias;

 private:
  Options opt_;
};

}  // namespace kg::nn

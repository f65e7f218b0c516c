// Pooling layers: MaxPool2d and AdaptiveAvgPool2d over core/ops/pool.h (no parameters).
#pragma once

#include <cstdint>

#include "nn/sequential.h"

namespace kg::nn {

class MaxPool2d : public UnaryModule {
 public:
  MaxPool2d(int64_t kernel, int64_t stride, int64_t padding)
      : kernel_(kernel), stride_(stride), padding_(padding) {}
  /// x: (B, C, H, W) -> (B, C, (H + 2 padding - kernel) / stride + 1, ...).
  Tensor forward(const Tensor& x) const override;

 private:
  int64_t kernel_, stride_, padding_;
};

class AdaptiveAvgPool2d : public UnaryModule {
 public:
  AdaptiveAvgPool2d(int64_t out_h, int64_t out_w) : out_h_(out_h), out_w_(out_w) {}
  /// x: (B, C, H, W) -> (B, C, out_h, out_w) with torch's adaptive bins.
  Tensor forward(const Tensor& x) const override;

 private:
  int64_t out_h_, out_w_;
};

}  // namespace kg::nn

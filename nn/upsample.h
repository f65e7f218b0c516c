// Upsample layer (torch.nn.Upsample with a scale factor): bilinear or nearest, over core/ops/resample.h.
#pragma once

#include <cstdint>

#include "nn/sequential.h"

namespace kg::nn {

class Upsample : public UnaryModule {
 public:
  enum class Mode { nearest, bilinear };
  struct Options {
    int64_t scale = 2;  // integer factor on H and W
    Mode mode = Mode::bilinear;
    bool align_corners = false;  // bilinear only
  };
  explicit Upsample(const Options& opt);
  /// x: (B, C, H, W) -> (B, C, scale H, scale W).
  Tensor forward(const Tensor& x) const override;

 private:
  Options opt_;
};

}  // namespace kg::nn

// Linear: y = x W^T + b (torch.nn.Linear), with PyTorch's default initialisation.
#pragma once

#include "core/random.h"
#include "nn/sequential.h"

namespace kg::nn {

class Linear : public UnaryModule {
 public:
  struct Options {
    int64_t in = 1, out = 1;
    bool bias = true;
  };
  /// weight (out, in) ~ kaiming_uniform(a = sqrt(5)); bias (out) ~ U(-1/sqrt(in), 1/sqrt(in)).
  Linear(const Options& opt, Generator& gen);
  /// x: (..., in) -> (..., out). Throws kg::Error when x's last dim is not `in`.
  Tensor forward(const Tensor& x) const override;
  const Options& options() const { return opt_; }

  Tensor weight, bias;  // "weight", "bias" (bias undefined when !opt.bias)

 private:
  Options opt_;
};

}  // namespace kg::nn

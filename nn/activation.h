// Activation layers (ReLU, LeakyReLU, PReLU, Mish, Sigmoid, Tanh, Softmax, LogSoftmax) over
// core/ops/activation.h.
#pragma once

#include <cstdint>

#include "nn/sequential.h"

namespace kg::nn {

class ReLU : public UnaryModule {
 public:
  Tensor forward(const Tensor& x) const override;
};

class LeakyReLU : public UnaryModule {
 public:
  explicit LeakyReLU(double negative_slope = 0.01) : slope_(negative_slope) {}
  Tensor forward(const Tensor& x) const override;
  double negative_slope() const { return slope_; }

 private:
  double slope_;
};

/// torch.nn.PReLU: a learnt slope "weight" of shape (num_parameters), one per channel (dim 1) or one shared
/// (num_parameters = 1, PyTorch's default), initialised to `init`.
class PReLU : public UnaryModule {
 public:
  explicit PReLU(int64_t num_parameters = 1, double init = 0.25);
  /// x: (B, C, ...) with C == num_parameters unless num_parameters == 1.
  Tensor forward(const Tensor& x) const override;
  Tensor weight;
};

class Mish : public UnaryModule {
 public:
  Tensor forward(const Tensor& x) const override;
};

class Sigmoid : public UnaryModule {
 public:
  Tensor forward(const Tensor& x) const override;
};

class Tanh : public UnaryModule {
 public:
  Tensor forward(const Tensor& x) const override;
};

/// Softmax / LogSoftmax along `dim` (PyTorch's implicit dim for 4-D input is 1, the channels: pass it here).
class Softmax : public UnaryModule {
 public:
  explicit Softmax(int64_t dim) : dim_(dim) {}
  Tensor forward(const Tensor& x) const override;

 private:
  int64_t dim_;
};

class LogSoftmax : public UnaryModule {
 public:
  explicit LogSoftmax(int64_t dim) : dim_(dim) {}
  Tensor forward(const Tensor& x) const override;

 private:
  int64_t dim_;
};

}  // namespace kg::nn

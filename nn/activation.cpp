// Activation layers: thin wrappers of the activation ops.
#include "nn/activation.h"

#include "core/ops.h"

namespace kg::nn {

Tensor ReLU::forward(const Tensor& x) const { return relu(x); }
Tensor LeakyReLU::forward(const Tensor& x) const { return leaky_relu(x, slope_); }

PReLU::PReLU(int64_t n, double init) {
  KG_CHECK(n >= 1, "PReLU: num_parameters must be >= 1, got ", n);
  weight = register_parameter("weight", full({n}, init));
}
Tensor PReLU::forward(const Tensor& x) const { return prelu(x, weight); }

Tensor Mish::forward(const Tensor& x) const { return mish(x); }
Tensor Sigmoid::forward(const Tensor& x) const { return sigmoid(x); }
Tensor Tanh::forward(const Tensor& x) const { return tanh(x); }
Tensor Softmax::forward(const Tensor& x) const { return softmax(x, dim_); }
Tensor LogSoftmax::forward(const Tensor& x) const { return log_softmax(x, dim_); }

}  // namespace kg::nn

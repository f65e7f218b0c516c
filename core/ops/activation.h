// Activations: relu, leaky_relu, prelu, mish, sigmoid, tanh, softplus, softmax and log_softmax over a dim.
// Elementwise ones go through the kernel table for contiguous f32 and plain loops (ref semantics) otherwise.
// All accept any strides and return a new contiguous tensor of x's shape; f32 and f64 only.
#pragma once

#include <cstdint>

#include "core/tensor.h"

namespace kg {

/// max(x, 0). Saves the output; subgradient relu'(0) = 0. relu(NaN) = NaN.
Tensor relu(const Tensor& x);
/// x > 0 ? x : slope * x. Saves the input; the gradient at 0 is `slope` (PyTorch's choice).
Tensor leaky_relu(const Tensor& x, double slope = 0.01);
/// x > 0 ? x : w * x with w = weight[c] along dim 1 (weight: (C,) with C = x.size(1)), or one shared value
/// (weight.numel() == 1; required when x.dim() < 2). Gradients to x and weight (the weight's is summed over
/// all other dims); at x == 0 the x-gradient is w and the weight-gradient 0 (PyTorch's choice). Saves x and
/// weight. Throws when weight's size matches neither 1 nor C, or dtypes differ.
Tensor prelu(const Tensor& x, const Tensor& weight);
/// x * tanh(softplus(x)) (PyTorch's Mish). Saves the input.
Tensor mish(const Tensor& x);
/// 1 / (1 + e^-x). Saves the output.
Tensor sigmoid(const Tensor& x);
/// Saves the output.
Tensor tanh(const Tensor& x);
/// log(1 + e^(beta x)) / beta, and x itself where beta * x > threshold (as torch.nn.functional.softplus).
/// Its gradient is sigmoid(beta x) (1 above the threshold). Saves the input.
Tensor softplus(const Tensor& x, double beta = 1.0, double threshold = 20.0);

/// e^x / sum(e^x) along dim, computed as e^(x - max) so no exponent overflows. Saves the output;
/// backward gx = y * (g - sum(g * y, dim)). Throws on a bad dim.
Tensor softmax(const Tensor& x, int64_t dim);
/// x - max - log(sum(e^(x - max))) along dim. Saves the output; backward gx = g - e^y * sum(g, dim).
Tensor log_softmax(const Tensor& x, int64_t dim);

}  // namespace kg

// The backward engine: iterative topological order, central broadcast reduction and accumulation.
#pragma once

#include "core/tensor.h"

namespace kg::autograd {

/// Runs backward from `root` with output gradient `grad` (same shape as root). See Tensor::backward.
void run_backward(const Tensor& root, const Tensor& grad, bool retain_graph);

/// Sums g over the dims that broadcasting expanded so that the result has `shape` (no-op when equal).
/// Throws kg::Error naming both shapes when g's shape cannot come from broadcasting `shape`.
Tensor sum_to(const Tensor& g, const Shape& shape);

}  // namespace kg::autograd

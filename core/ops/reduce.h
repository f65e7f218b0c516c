// Reductions over dims: sum and mean; max/min with indices, var, norm, argmax (all in core/ops/reduce.cpp).
#pragma once

#include <vector>

#include "core/tensor.h"

namespace kg {

/// Sum over `dims` (negative dims count from the end); keepdim leaves size-1 dims. Accumulates in double
/// for f32 inputs over each output element's range (results reproducible for a given shape).
Tensor sum(const Tensor& x, const std::vector<int64_t>& dims, bool keepdim = false);
/// Sum of all elements (0-d).
Tensor sum(const Tensor& x);
Tensor mean(const Tensor& x, const std::vector<int64_t>& dims, bool keepdim = false);
Tensor mean(const Tensor& x);

/// Max / min over one dim: values and i64 indices (first occurrence). Gradient flows to the chosen element.
struct ValuesIndices {
  Tensor values, indices;
};
ValuesIndices max(const Tensor& x, int64_t dim, bool keepdim = false);
ValuesIndices min(const Tensor& x, int64_t dim, bool keepdim = false);
/// Max / min of all elements (0-d); gradient to the first maximal element.
Tensor max(const Tensor& x);
Tensor min(const Tensor& x);
/// Index (i64) of the first max / min over dim; not differentiable.
Tensor argmax(const Tensor& x, int64_t dim, bool keepdim = false);
Tensor argmin(const Tensor& x, int64_t dim, bool keepdim = false);
/// Variance over dims; `correction` 1 is the unbiased (Bessel) estimate as in torch.var, 0 the population
/// one.
Tensor var(const Tensor& x, const std::vector<int64_t>& dims, int64_t correction = 1, bool keepdim = false);
/// p-norm over dims (p = 2: sqrt of the sum of squares; its gradient at 0 is taken as 0).
Tensor norm(const Tensor& x, const std::vector<int64_t>& dims, double p = 2.0, bool keepdim = false);

}  // namespace kg

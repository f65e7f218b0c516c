// Sorting ops: argsort, sort and topk (the k-NN helpers).
#pragma once

#include <cstdint>

#include "core/ops/reduce.h"
#include "core/tensor.h"

namespace kg {

/// Indices (i64) that sort x along dim, ascending unless `descending`; stable (ties keep their order) and NaN
/// sorts as the largest value (as in PyTorch). Not differentiable.
Tensor argsort(const Tensor& x, int64_t dim = -1, bool descending = false);
/// Values and indices sorted along dim (values = gather(x, dim, indices): differentiable in x).
ValuesIndices sort(const Tensor& x, int64_t dim = -1, bool descending = false);
/// The k largest (largest = true) or smallest elements along dim, sorted best first, ties broken by the lower
/// index; x: (..., D, ...) -> values and i64 indices (..., k, ...). Values are gather(x, dim, indices), so
/// the gradient flows to the chosen elements; indices are not differentiable. For k-NN: topk(dist, k, -1,
/// false). Throws unless 0 <= k <= D.
ValuesIndices topk(const Tensor& x, int64_t k, int64_t dim = -1, bool largest = true);

}  // namespace kg

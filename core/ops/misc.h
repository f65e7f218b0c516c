// Miscellaneous ops: cross product, dropout / dropout2d, one_hot, argsort and topk (k-NN helpers).
#pragma once

#include <cstdint>

#include "core/dtype.h"
#include "core/ops/reduce.h"
#include "core/tensor.h"

namespace kg {

class Generator;

/// Cross product of 3-vectors along dim: a, b: (..., 3, ...) broadcasting with each other -> broadcast shape.
/// f32/f64, differentiable in both (composite of slices, mul, sub, cat). Throws when size(dim) != 3.
Tensor cross(const Tensor& a, const Tensor& b, int64_t dim = -1);

/// Inverted dropout: in training each element is zeroed with probability p and the rest scaled by 1/(1-p);
/// p = 1 zeroes everything. Identity (x itself) when !train or p == 0. The mask (0 or 1/(1-p), x's dtype) is
/// drawn from `gen` in row-major order and saved for backward (gx = g * mask). Throws unless 0 <= p <= 1.
Tensor dropout(const Tensor& x, double p, bool train, Generator& gen);
/// Channel-wise dropout: x: (B, C, ...) with dim >= 2; whole (b, c) planes are zeroed together (one draw per
/// (b, c), row-major). Otherwise as dropout; saves the (B, C, 1, ...) mask.
Tensor dropout2d(const Tensor& x, double p, bool train, Generator& gen);

/// labels: i64 of any shape with values in [0, num_classes) -> labels.shape + (num_classes,) of `dtype`, 1 at
/// the label. num_classes = -1 takes max(labels) + 1 (as torch.nn.functional.one_hot). Not differentiable.
/// Throws on a non-i64 input or a label out of range (naming the value and its position).
Tensor one_hot(const Tensor& labels, int64_t num_classes = -1, DType dtype = DType::i64);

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

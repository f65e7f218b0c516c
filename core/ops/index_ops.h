// Index ops: gather / index_select / scatter_add along a dim (torch semantics), the neighbour and point
// gathers of RandLA-Net and the graph convolutions, masked_select and masked_fill; one_hot.
// Indices are i64 tensors and are never differentiable; every index value is bounds-checked and a bad one
// throws kg::Error naming the op, the value, its position and the size of the indexed dim.
#pragma once

#include <cstdint>

#include "core/tensor.h"

namespace kg {

/// torch.gather: out[i][j][k] = x[i][index[i][j][k]][k] for dim = 1 (likewise for any dim).
/// x: any shape and dtype; index: i64 with x's ndim and index.size(d) <= x.size(d) for d != dim
/// -> out: index's shape, x's dtype. Backward scatter-adds the gradient into zeros of x's shape
/// (saves index). Throws on a dtype/ndim/size mismatch or an index outside [0, x.size(dim)).
Tensor gather(const Tensor& x, int64_t dim, const Tensor& index);

/// Rows of x along dim picked by a 1-D (or 0-d) i64 index: x: (..., D, ...), index: (L,) -> (..., L, ...).
/// Backward scatter-adds into zeros (saves index). Throws on a bad index dtype/ndim or value.
Tensor index_select(const Tensor& x, int64_t dim, const Tensor& index);

/// In place, not recorded: self[i][index[i][j][k]][k] += src[i][j][k] for dim = 1
/// (torch.Tensor.scatter_add_). index: i64 with self's ndim, index.size(d) <= src.size(d) for all d and <=
/// self.size(d) for d != dim; src has self's dtype. Throws when self requires grad in grad mode, or on bad
/// shapes/values.
void scatter_add_(const Tensor& self, int64_t dim, const Tensor& index, const Tensor& src);
/// Out of place and differentiable: a copy of self with src scatter-added; gradient g to self and
/// gather(g, dim, index) (zero-padded to src's shape) to src. Saves index.
Tensor scatter_add(const Tensor& self, int64_t dim, const Tensor& index, const Tensor& src);

/// Neighbour features: out[b, c, m, k] = feats[b, c, idx[b, m, k]].
/// feats: (B, C, N) f32/f64 (any strides), idx: (B, M, K) i64 with values in [0, N) -> (B, C, M, K).
/// Parallel over B x C rows. Backward (saves a validated i32 copy of idx) scatter-adds each gradient row into
/// its own feature row, so threads never write the same memory. Throws on bad shapes, N >= 2^31 or a bad
/// index.
Tensor gather_neighbors(const Tensor& feats, const Tensor& idx);
/// Point features: out[b, c, m] = feats[b, c, idx[b, m]]; feats: (B, C, N), idx: (B, M) i64 -> (B, C, M).
/// As gather_neighbors with K = 1.
Tensor gather_points(const Tensor& feats, const Tensor& idx);

/// The elements of x where mask is true, in row-major order of broadcast_shapes(x, mask) -> (count,).
/// mask: b8. Differentiable in x (saves the mask). Throws when mask is not b8 or the shapes do not broadcast.
Tensor masked_select(const Tensor& x, const Tensor& mask);
/// x with `value` where mask (b8, broadcastable to x's shape) is true -> x's shape. The gradient to x is zero
/// at the filled elements.
Tensor masked_fill(const Tensor& x, const Tensor& mask, double value);

/// labels: i64 of any shape with values in [0, num_classes) -> labels.shape + (num_classes,) of `dtype`, 1 at
/// the label. num_classes = -1 takes max(labels) + 1 (as torch.nn.functional.one_hot). Not differentiable.
/// Throws on a non-i64 input or a label out of range (naming the value and its position).
Tensor one_hot(const Tensor& labels, int64_t num_classes = -1, DType dtype = DType::i64);

}  // namespace kg

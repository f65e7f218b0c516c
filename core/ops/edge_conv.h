// Fused neighbour gather + max ops for graph convolutions: EdgeConv's edge stage (gather, BatchNorm over the
// edges, Mish, max over the K neighbours) in one pass, without the (B, O, M, K) edge tensors.
#pragma once

#include <cstdint>

#include "core/tensor.h"

namespace kg {

/// EdgeConv's edge stage (DGCNN; KGpose's local graph embedding):
///   e[b, o, m, k] = centre[b, o, m] − feats[b, o, idx[b, m, k]]
///   out[b, o, m]  = max over k of mish(batch_norm(e))[b, o, m, k]
/// the same as max(mish(batch_norm(sub(centre.unsqueeze(3), gather_neighbors(feats, idx)), weight, bias,
/// running_mean, running_var, training, momentum, eps)), 3).values, with batch_norm's semantics (batch mean
/// and biased variance over (B, M, K) when training or without running stats; running stats updated in place
/// with the unbiased variance when training), and max's (the first maximum over k wins; NaN is the maximum).
/// centre: (B, O, M), feats: (B, O, N), f32 or f64 (one dtype), any strides; idx: (B, M, K) i64 in [0, N);
/// weight, bias, running_mean, running_var: (O) or undefined -> (B, O, M).
/// Memory: O(B·O·M) saved instead of several (B, O, M, K) tensors. Differentiable in centre, feats, weight
/// and bias (idx and the running stats are constants). Backward saves centre, feats, an i32 copy of idx, the
/// arg-max k of every output, and the per-channel mean and 1/sqrt(var + eps); it recomputes the edges in
/// one pass (gradient of the batch statistics included) and scatters into each feature row from one thread.
/// Throws kg::Error on bad shapes or dtypes, an index outside [0, N), N >= 2^31, training with one edge per
/// channel, or running stats that require grad.
Tensor edge_bn_mish_max(const Tensor& centre, const Tensor& feats, const Tensor& idx, const Tensor& weight,
                        const Tensor& bias, const Tensor& running_mean, const Tensor& running_var,
                        bool training, double momentum = 0.1, double eps = 1e-5);

}  // namespace kg

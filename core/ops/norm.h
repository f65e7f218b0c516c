// Normalisation ops: batch_norm (training with batch statistics and running-stat updates, or eval with the
// running statistics) and layer_norm. f32 (kernel-table inner loops) and f64 (plain loops); any strides.
#pragma once

#include <cstdint>

#include "core/tensor.h"

namespace kg {

/// torch.nn.functional.batch_norm. x: (B, C, ...) with any trailing dims ((B, C), (B, C, N), (B, C, H, W));
/// weight, bias, running_mean, running_var: (C) or undefined. Returns y with x's shape.
/// - training (or no running stats given): normalises with the batch mean and biased variance over all dims
///   but C; when training and running stats are given, updates them in place (not recorded by autograd):
///   running = (1 - momentum) * running + momentum * batch, with the UNBIASED variance for running_var.
/// - eval: normalises with running_mean / running_var (treated as constants).
/// y = (x - mean) / sqrt(var + eps) * weight + bias (weight 1 / bias 0 when undefined).
/// Backward (x, weight, bias) saves x and the per-channel mean and 1/sqrt(var + eps).
/// Throws kg::Error on rank < 2, a (C) tensor of another size or dtype, training with a single value per
/// channel, or running stats that require grad.
Tensor batch_norm(const Tensor& x, const Tensor& weight, const Tensor& bias, const Tensor& running_mean,
                  const Tensor& running_var, bool training, double momentum = 0.1, double eps = 1e-5);

/// torch.nn.functional.layer_norm over the last `normalized_ndim` dims of x (biased variance).
/// weight, bias: x's last normalized_ndim dims, or undefined. Backward saves x, mean and 1/std per row.
/// Throws kg::Error when normalized_ndim is not in [1, x.dim()] or weight/bias have another shape or dtype.
Tensor layer_norm(const Tensor& x, int64_t normalized_ndim, const Tensor& weight, const Tensor& bias,
                  double eps = 1e-5);

}  // namespace kg

// Synchronised batch norm: the training-mode batch_norm whose per-channel statistics (forward) and gradient
// sums (backward) are summed over several processes by a StatReducer, so that R processes with batches
// B_1..B_R normalise exactly as one process with the concatenated batch. The reducer is an interface so that
// core/ knows nothing of MPI (train/distributed_mpi.cpp implements it; tests use in-process ones).
#pragma once

#include <cstdint>
#include <memory>

#include "core/tensor.h"

namespace kg {

/// Sums small double vectors over the participating processes. sum() is a collective: every process must
/// call it the same number of times, in the same order, with the same n (sync_batch_norm guarantees this as
/// long as every process runs the same layers in the same order on batches of the same rank >= 2).
class StatReducer {
 public:
  virtual ~StatReducer() = default;
  /// In place: data[i] = sum over all processes of their data[i], for i in [0, n). Throws kg::Error on a
  /// communication failure.
  virtual void sum(double* data, int64_t n) = 0;
};

/// torch.nn.SyncBatchNorm's training forward. x: (B, C, ...) on this process (B may differ between
/// processes, even be 0); weight, bias, running_mean, running_var: (C) or undefined (running stats both or
/// neither). Returns y with x's shape.
/// - mean and biased variance per channel over every process's B x (trailing dims) values: the count and
///   the sum are reduced first, then the sum of squares about the global mean (two reductions of C+1 and C
///   doubles; about the exact mean, so no cancellation for data with a large mean),
/// - running stats (when given) are updated in place with the global mean and the UNBIASED global variance,
///   identically on every process,
/// - y = (x - mean) / sqrt(var + eps) * weight + bias.
/// Backward (x, weight, bias) saves x, mean, 1/sqrt(var + eps) and the reducer; it sums sum(gy) and
/// sum(gy * (x - mean)) over the processes (one reduction of 2C doubles, only when x needs a gradient) for
/// the gradient of x. The weight and bias gradients are this process's share (its own sums): averaging them
/// over processes, as the data-parallel gradient all-reduce does, gives the gradient of the mean loss.
/// Throws kg::Error on rank < 2, f32/f64 mismatch, a (C) tensor of another size or dtype, running stats that
/// require grad, a null reducer, or a global count of at most 1 value per channel (thrown on every process).
Tensor sync_batch_norm(const Tensor& x, const Tensor& weight, const Tensor& bias, const Tensor& running_mean,
                       const Tensor& running_var, double momentum, double eps,
                       const std::shared_ptr<StatReducer>& reducer);

}  // namespace kg

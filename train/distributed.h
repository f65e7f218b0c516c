// Distributed: the process group of a data-parallel run (Open MPI when built with KG_WITH_MPI, else a
// single-process stand-in), its collectives over raw buffers, and the tensor-level helpers the trainer calls:
// broadcast of a module's weights and buffers, scalar reductions and the stat reducer for synchronised
// BatchNorm. Gradient buckets are in distributed_grad.h, the sharded sampler in distributed_sampler.h.
//
// Every collective below must be called by every rank, in the same order, with the same counts; a rank that
// skips one makes the others wait forever. Only the thread that constructed Distributed may call them
// (MPI_THREAD_FUNNELED); compute threads (OpenMP) and data-loader threads never do.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/ops/sync_norm.h"
#include "core/tensor.h"
#include "nn/batch_norm.h"
#include "nn/module.h"

namespace kg::train {

class Distributed {
 public:
  /// Joins the process group. Under `mpirun -np N` each process gets its rank in [0, N); started directly
  /// (no MPI launcher's environment, MPI not initialised yet), the program is a group of one that does not
  /// initialise MPI at all (Open MPI's singleton start would cost seconds). Initialises MPI unless it is
  /// already initialised (then it also leaves finalising to its owner). argc/argv may be rewritten by MPI.
  /// Without MPI support this is always rank 0 of 1. Throws kg::Error when MPI was already finalised or
  /// fails to start.
  Distributed(int& argc, char**& argv);
  /// The same without command-line arguments (tests).
  Distributed();
  /// Finalises MPI when this object initialised it. If an exception is propagating and the group has more
  /// than one process, calls MPI_Abort instead: the other ranks may be blocked in a collective and would
  /// otherwise hang forever.
  ~Distributed();
  Distributed(const Distributed&) = delete;
  Distributed& operator=(const Distributed&) = delete;

  int rank() const { return rank_; }
  int world_size() const { return world_size_; }
  /// Rank 0: the one process that logs, writes checkpoints and evaluates.
  bool is_main() const { return rank_ == 0; }
  /// Whether this build has MPI support (KG_WITH_MPI found Open MPI at configure time).
  static bool compiled_with_mpi();
  /// "mpi (Open MPI v4.1.4), rank 0 of 2" or "local (built without MPI), rank 0 of 1", for logs.
  std::string description() const;

  /// Blocks until every rank has reached it.
  void barrier() const;
  /// A barrier that sleeps between polls (MPI_Ibarrier, then MPI_Test about every `poll_ms` ms) instead of
  /// busy-waiting as MPI's blocking calls do: for ranks waiting while rank 0 alone validates or writes a
  /// checkpoint, so that they leave the cores to it. Same contract as barrier().
  void idle_barrier(int poll_ms = 2) const;
  /// Ends every process of the job with `code` (MPI_Abort); without MPI, std::exit(code).
  [[noreturn]] void abort(int code) const;

  // ---- collectives over raw buffers (in place, any count; counts above INT_MAX are split) ----
  void broadcast_bytes(void* data, int64_t bytes, int root = 0) const;
  void all_reduce_sum(float* data, int64_t n) const;
  void all_reduce_sum(double* data, int64_t n) const;
  void all_reduce_sum(int64_t* data, int64_t n) const;
  void all_reduce_max(double* data, int64_t n) const;
  void all_reduce_min(double* data, int64_t n) const;

  /// A non-blocking in-place sum (MPI_Iallreduce): the buffer must stay alive and untouched until
  /// wait(handle). Handles are positive; wait() on an unknown or already waited handle throws kg::Error.
  using Handle = int64_t;
  Handle start_all_reduce_sum(float* data, int64_t n) const;
  Handle start_all_reduce_sum(double* data, int64_t n) const;
  void wait(Handle handle) const;

  // ---- tensor-level helpers ----
  /// Overwrites every tensor (any dtype, contiguous or not) with rank `root`'s values, in order. The list
  /// must have the same length, shapes and dtypes on every rank; the shapes/dtypes are checked first
  /// (one small all-reduce), and a mismatch throws kg::Error on every rank naming the first bad index.
  void broadcast(const std::vector<Tensor>& tensors, int root = 0) const;
  /// broadcast() of the module's parameters and buffers (state_dict order: every key, so BatchNorm running
  /// stats and num_batches_tracked too). Call once after building (or loading) the model and before the
  /// first step, so that every rank starts from rank 0's weights whatever its seed.
  void broadcast_module(const nn::Module& module, int root = 0) const;
  /// Sums of scalars over ranks (loss sums, metric counts). The vector forms reduce all entries in one call.
  double all_reduce_sum(double value) const;
  int64_t all_reduce_sum(int64_t value) const;
  std::vector<double> all_reduce_sum(std::vector<double> values) const;
  /// Mean over ranks of one value per rank.
  double all_reduce_mean(double value) const;
  /// Whether `flag` is true on any rank (e.g. "this rank saw a NaN loss": everyone stops together).
  bool any(bool flag) const;

  /// A StatReducer summing over this group, for synchronised BatchNorm (nn::set_batch_norm_stat_reducer).
  /// It refers to this object: remove it from the network before Distributed goes away (SyncBatchNormScope
  /// does).
  std::shared_ptr<StatReducer> stat_reducer() const;

 private:
  struct Impl;
  void init(int* argc, char*** argv);
  std::unique_ptr<Impl> impl_;
  int rank_ = 0;
  int world_size_ = 1;
};

/// Synchronised BatchNorm for its lifetime: sets dist.stat_reducer() on every batch norm of `net` when
/// `enabled` and the group has more than one process (with one process plain batch_norm is already exact and
/// stays bit-identical), and restores each layer's previous reducer on destruction. Construct it after
/// Distributed and the network, so it is destroyed first.
class SyncBatchNormScope {
 public:
  SyncBatchNormScope(const Distributed& dist, nn::Module& net, bool enabled);
  SyncBatchNormScope(const SyncBatchNormScope&) = delete;
  SyncBatchNormScope& operator=(const SyncBatchNormScope&) = delete;
  /// Whether this scope set a reducer.
  bool active() const { return scope_.has_value(); }

 private:
  std::optional<nn::BatchNormStatReducerScope> scope_;
};

}  // namespace kg::train

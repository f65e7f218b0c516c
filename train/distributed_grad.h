// GradientReducer: averages parameter gradients over the ranks of a Distributed group in buckets (PyTorch
// DDP's scheme): each bucket's gradients are flattened into one contiguous buffer, summed in place with a
// non-blocking all-reduce (MPI_Iallreduce, MPI_IN_PLACE) and divided by the world size.
//
// When to call (core/autograd has no per-parameter "gradient ready" hook, so the whole backward finishes
// first): after loss.backward() and before grad clipping / optimizer.step(), every rank calls
// all_reduce_mean(). It packs and starts the buckets one after another (the last parameters first, as their
// gradients are the first ones backward produces) and then waits and unpacks, so packing of bucket k+1
// overlaps the transfer of bucket k. start_bucket()/mark_ready()/finish() are the finer interface for a
// future gradient hook that starts a bucket as soon as backward has produced all of its gradients.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "train/distributed.h"
#include "train/optimizer.h"

namespace kg::train {

class GradientReducer {
 public:
  static constexpr int64_t kDefaultBucketBytes = int64_t{25} << 20;  // PyTorch DDP's bucket_cap_mb = 25

  /// Assigns `params` (nn::Module::named_parameters() order; the same list on every rank) to buckets: in
  /// reverse order, one dtype per bucket (f32 or f64), each at most `bucket_bytes` unless a single
  /// parameter is larger. Keeps a reference to `dist`, which must outlive this object.
  /// Throws kg::Error on bucket_bytes < 1, an undefined parameter or one that is not f32/f64.
  GradientReducer(const Distributed& dist, std::vector<NamedParameter> params,
                  int64_t bucket_bytes = kDefaultBucketBytes);
  /// Waits for any bucket still in flight (its result is dropped).
  ~GradientReducer();
  GradientReducer(const GradientReducer&) = delete;
  GradientReducer& operator=(const GradientReducer&) = delete;

  int64_t num_buckets() const { return static_cast<int64_t>(buckets_.size()); }
  /// Names of the parameters in bucket b, in packing order.
  std::vector<std::string> bucket_names(int64_t b) const;
  /// The bucket holding parameter i (index into the constructor's list).
  int64_t bucket_of(size_t param_index) const;

  /// Every rank, after backward: .grad of every parameter becomes the mean over ranks of its .grad. A
  /// gradient undefined on some ranks counts as zeros there (the mean still divides by world_size, as DDP);
  /// a gradient undefined on every rank stays undefined (AdamW then skips it on every rank alike). Existing
  /// contiguous gradients of the parameter's dtype are overwritten in place, others are replaced.
  /// With world_size 1 this returns at once and changes nothing.
  void all_reduce_mean();

  /// Packs bucket b's gradients and starts its all-reduce. Buckets must be started in the same order on
  /// every rank. Throws if b was already started since the last finish().
  void start_bucket(int64_t b);
  /// Declares parameter i's gradient final; starts its bucket when all of the bucket's parameters are
  /// marked. Throws if i was already marked since the last finish().
  void mark_ready(size_t param_index);
  /// Starts the buckets not started yet (in index order), waits for all and writes the means into .grad.
  void finish();

  /// Bytes moved per all_reduce_mean() (buffer sizes including one presence flag per parameter).
  int64_t buffer_bytes() const;

 private:
  struct Bucket {
    DType dtype = DType::f32;
    std::vector<size_t> params;    // indices into params_
    std::vector<int64_t> offsets;  // element offset of each parameter in the buffer
    int64_t numel = 0;             // gradient elements; the buffer has numel + params.size() entries
    std::vector<float> f32;
    std::vector<double> f64;
    Distributed::Handle handle = 0;
    bool started = false;
    size_t ready = 0;
  };
  void unpack(Bucket& b);

  const Distributed& dist_;
  std::vector<NamedParameter> params_;
  std::vector<Bucket> buckets_;
  std::vector<int64_t> bucket_of_;
  std::vector<bool> marked_;
};

}  // namespace kg::train

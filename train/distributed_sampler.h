// Sharded per-epoch sampling for data-parallel training (torch.utils.data.DistributedSampler's scheme):
// one global permutation per (seed, epoch), the same on every rank, padded by wrapping around to a multiple
// of world_size * batch_size, and rank r taking positions r, r + W, r + 2W, ... of it.
//
// Consequences the trainer can rely on: the shards of one epoch are disjoint as positions and together hold
// every index at least once; every rank has the same number of indices and therefore of (full) batches, so
// collectives stay matched; and global step b of a W-rank run (batch B per rank) sees exactly the samples of
// step b of a single-process run with batch W*B and the same seed. data::DataLoader already shards its epoch
// order the same way (LoaderOptions::rank / world_size; it drops the tail instead of padding); this helper is
// for index lists outside the loader (evaluation splits, custom loops).
#pragma once

#include <cstdint>
#include <vector>

namespace kg::train {

struct ShardOptions {
  bool shuffle = true;     ///< false: the global order is 0, 1, ..., n-1 (still padded and sharded)
  int64_t batch_size = 1;  ///< per-rank batch; the padded length is a multiple of world_size * batch_size
};

/// Length of every rank's shard: ceil(n / (W * batch)) * batch. Throws kg::Error on n < 1, W < 1 or batch
/// < 1.
int64_t shard_size(int64_t dataset_size, int world_size, int64_t batch_size = 1);

/// This rank's dataset indices for `epoch`, in order (batch k = entries [k*batch, (k+1)*batch)).
/// The global permutation is Fisher-Yates with kg::Generator::derive(seed, {epoch, kShardStream}).
/// Throws kg::Error on dataset_size < 1, world_size < 1, rank outside [0, world_size), epoch < 0 or
/// batch_size < 1.
std::vector<int64_t> shard_indices(int64_t dataset_size, int64_t epoch, uint64_t seed, int rank,
                                   int world_size, const ShardOptions& opt = {});

/// The padded global order itself (what all shards interleave), for tests and single-process comparisons.
std::vector<int64_t> global_order(int64_t dataset_size, int64_t epoch, uint64_t seed, int world_size,
                                  const ShardOptions& opt = {});

/// Stream key of Generator::derive(seed, {epoch, key}) for the permutation.
inline constexpr uint64_t kShardStream = 0x5368617264ull;  // "Shard"

}  // namespace kg::train

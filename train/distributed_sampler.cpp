// shard_indices / global_order: one seeded permutation per epoch, wrapped to the padded length, interleaved
// over ranks.
#include "train/distributed_sampler.h"

#include <numeric>
#include <utility>

#include "core/check.h"
#include "core/random.h"

namespace kg::train {

int64_t shard_size(int64_t dataset_size, int world_size, int64_t batch_size) {
  KG_CHECK(dataset_size >= 1, "shard_size: dataset_size must be >= 1, got ", dataset_size);
  KG_CHECK(world_size >= 1, "shard_size: world_size must be >= 1, got ", world_size);
  KG_CHECK(batch_size >= 1, "shard_size: batch_size must be >= 1, got ", batch_size);
  const int64_t step = static_cast<int64_t>(world_size) * batch_size;
  return (dataset_size + step - 1) / step * batch_size;
}

std::vector<int64_t> global_order(int64_t dataset_size, int64_t epoch, uint64_t seed, int world_size,
                                  const ShardOptions& opt) {
  const int64_t per_rank = shard_size(dataset_size, world_size, opt.batch_size);
  KG_CHECK(epoch >= 0, "global_order: epoch must be >= 0, got ", epoch);
  std::vector<int64_t> perm(static_cast<size_t>(dataset_size));
  std::iota(perm.begin(), perm.end(), int64_t{0});
  if (opt.shuffle) {
    Generator gen = Generator::derive(seed, {static_cast<uint64_t>(epoch), kShardStream});
    shuffle(perm.begin(), perm.end(), gen);
  }
  // Pad by wrapping around (repeatedly when the dataset is smaller than one global batch).
  const size_t total = static_cast<size_t>(per_rank) * static_cast<size_t>(world_size);
  std::vector<int64_t> order(total);
  for (size_t i = 0; i < total; ++i) order[i] = perm[i % perm.size()];
  return order;
}

std::vector<int64_t> shard_indices(int64_t dataset_size, int64_t epoch, uint64_t seed, int rank,
                                   int world_size, const ShardOptions& opt) {
  KG_CHECK(world_size >= 1 && rank >= 0 && rank < world_size, "shard_indices: rank ", rank,
           " outside [0, world_size = ", world_size, ")");
  const std::vector<int64_t> order = global_order(dataset_size, epoch, seed, world_size, opt);
  std::vector<int64_t> mine;
  mine.reserve(order.size() / static_cast<size_t>(world_size));
  for (size_t i = static_cast<size_t>(rank); i < order.size(); i += static_cast<size_t>(world_size))
    mine.push_back(order[i]);
  return mine;
}

}  // namespace kg::train

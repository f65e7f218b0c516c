// DataLoader: std::thread workers, a bounded, ordered prefetch queue, per-epoch shuffling, the real/synthetic
// mixing ratio and a distributed shard. No OpenMP here (design.md: no nested parallel regions).
#pragma once

#include <atomic>
#include <climits>
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "data/sample.h"
#include "data/ycb_video.h"

namespace kg::data {

struct LoaderOptions {
  int64_t batch_size = 4;
  int num_workers = 2;
  int prefetch_batches = 4;  ///< batches built ahead of the consumer (bounds memory)
  bool shuffle = true;
  bool drop_last = true;  ///< drop a final incomplete batch
  uint64_t seed = 0;
  /// < 0: use the list as is (shuffled when `shuffle`). In [0, 1]: every slot independently draws a random
  /// real frame with this probability, else a random synthetic frame (FFB6D: 0.2).
  double real_ratio = -1;
  int64_t epoch_size = 0;  ///< samples per epoch over all ranks; 0 = the list size
  int rank = 0, world_size = 1;
  int max_retries = 10;           ///< substitute frames tried for a bad frame before the slot is dropped
  bool report_bad_frames = true;  ///< print each bad frame's error once to stderr
  /// Added to each loader thread's nice value (Linux), 0..19: below the compute threads' priority the loader
  /// fills their idle time instead of preempting one of them inside a parallel region (which stalls the
  /// other at the region's end). 0 leaves the priority as it is.
  int nice = 10;
};

/// Iterates batches of a dataset. Batch b of epoch e is the same for a given (seed, rank, world_size,
/// options) whatever the number of workers or timing: sample slot p uses Generator::derive(seed, {e, p,
/// attempt}). A frame whose load throws (kg::Error or another std::exception) is reported, counted and
/// replaced by a deterministic substitute.
///
///   DataLoader dl(ds, opt);
///   for (int64_t e = 0; e < epochs; ++e) { dl.start_epoch(e); while (auto b = dl.next()) train(*b); }
class DataLoader {
 public:
  /// Throws kg::Error on bad options (batch_size < 1, rank outside [0, world_size), a real_ratio that needs
  /// real or synthetic frames the list lacks).
  DataLoader(std::shared_ptr<const YcbVideoDataset> dataset, LoaderOptions opt);
  ~DataLoader();
  DataLoader(const DataLoader&) = delete;
  DataLoader& operator=(const DataLoader&) = delete;

  /// Stops any running epoch and starts epoch e (workers begin prefetching).
  void start_epoch(int64_t epoch);
  /// The next batch in order, or nullopt at the end of the epoch. Rethrows an unexpected worker exception.
  std::optional<Batch> next();
  /// Batches per epoch for this rank.
  int64_t num_batches() const { return num_batches_; }
  /// Dataset positions of this rank's samples in epoch e, in batch order (before bad-frame substitution).
  std::vector<size_t> epoch_order(int64_t epoch) const;

  /// Bad frames met so far (each failed load counts once) and the distinct frame ids with their messages.
  int64_t bad_frame_count() const { return bad_count_.load(); }
  std::vector<std::string> bad_frame_messages() const;
  /// The nice value a worker thread runs at once it has started (INT_MIN before any has).
  int worker_nice() const { return worker_nice_.load(); }

 private:
  void stop();
  void worker();
  Batch make_batch(int64_t b);

  std::shared_ptr<const YcbVideoDataset> ds_;
  LoaderOptions opt_;
  int64_t num_batches_ = 0;
  int64_t epoch_ = -1;
  std::vector<size_t> order_;     // this rank's dataset positions
  std::vector<int64_t> slot_of_;  // global slot index of each entry of order_

  std::vector<std::thread> threads_;
  std::mutex mu_;
  std::condition_variable cv_;
  bool stop_ = false;
  int64_t next_build_ = 0, next_out_ = 0;
  std::map<int64_t, Batch> ready_;
  std::exception_ptr error_;

  std::atomic<int64_t> bad_count_{0};
  std::atomic<int> worker_nice_{INT_MIN};
  mutable std::mutex bad_mu_;
  std::map<std::string, std::string> bad_msgs_;
};

}  // namespace kg::data

// Worker threads build batches out of order; next() hands them out in order from a bounded reorder map.
#include "data/dataloader.h"

#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>

#include "core/check.h"
#include "core/random.h"

namespace kg::data {

namespace {
constexpr uint64_t kOrderKey = 0x6f72646572ULL;  // "order": the epoch order's own stream
}

DataLoader::DataLoader(std::shared_ptr<const YcbVideoDataset> dataset, LoaderOptions opt)
    : ds_(std::move(dataset)), opt_(opt) {
  KG_CHECK(ds_ != nullptr, "DataLoader: no dataset");
  KG_CHECK(opt_.batch_size >= 1, "DataLoader: batch_size must be >= 1, got ", opt_.batch_size);
  KG_CHECK(opt_.num_workers >= 1, "DataLoader: num_workers must be >= 1, got ", opt_.num_workers);
  KG_CHECK(opt_.prefetch_batches >= 1, "DataLoader: prefetch_batches must be >= 1");
  KG_CHECK(opt_.nice >= 0 && opt_.nice <= 19, "DataLoader: nice must be in [0, 19], got ", opt_.nice);
  KG_CHECK(opt_.world_size >= 1 && opt_.rank >= 0 && opt_.rank < opt_.world_size, "DataLoader: rank ",
           opt_.rank, " outside [0, world_size = ", opt_.world_size, ")");
  if (opt_.real_ratio >= 0) {
    KG_CHECK(opt_.real_ratio <= 1, "DataLoader: real_ratio must be in [0, 1], got ", opt_.real_ratio);
    KG_CHECK(opt_.real_ratio == 0 || !ds_->real_indices().empty(), "DataLoader: real_ratio ", opt_.real_ratio,
             " but the list has no real frame");
    KG_CHECK(opt_.real_ratio == 1 || !ds_->synthetic_indices().empty(), "DataLoader: real_ratio ",
             opt_.real_ratio, " but the list has no synthetic frame");
  }
  const int64_t total = opt_.epoch_size > 0 ? opt_.epoch_size : static_cast<int64_t>(ds_->size());
  const int64_t per_rank = total / opt_.world_size;
  num_batches_ =
      opt_.drop_last ? per_rank / opt_.batch_size : (per_rank + opt_.batch_size - 1) / opt_.batch_size;
}

DataLoader::~DataLoader() { stop(); }

std::vector<size_t> DataLoader::epoch_order(int64_t epoch) const {
  const int64_t total = opt_.epoch_size > 0 ? opt_.epoch_size : static_cast<int64_t>(ds_->size());
  Generator gen = Generator::derive(opt_.seed, {static_cast<uint64_t>(epoch), kOrderKey});
  std::vector<size_t> global(static_cast<size_t>(total));
  if (opt_.real_ratio >= 0) {
    const auto& real = ds_->real_indices();
    const auto& syn = ds_->synthetic_indices();
    for (auto& g : global) {
      const bool pick_real = gen.uniform() < opt_.real_ratio;
      g = pick_real ? real[gen.randint(real.size())] : syn[gen.randint(syn.size())];
    }
  } else {
    const size_t n = ds_->size();
    std::vector<size_t> perm(n);
    for (size_t i = 0; i < n; ++i) perm[i] = i;
    // Cycle through fresh permutations when the epoch is longer than the list.
    for (size_t p = 0; p < global.size(); ++p) {
      if (p % n == 0 && opt_.shuffle) shuffle(perm.begin(), perm.end(), gen);
      global[p] = perm[p % n];
    }
  }
  // Rank r takes global slots r, r + W, r + 2W, ... (equal counts: the tail remainder is dropped).
  const int64_t per_rank = total / opt_.world_size;
  std::vector<size_t> mine(static_cast<size_t>(per_rank));
  for (int64_t i = 0; i < per_rank; ++i)
    mine[static_cast<size_t>(i)] = global[static_cast<size_t>(i * opt_.world_size + opt_.rank)];
  return mine;
}

void DataLoader::stop() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  for (auto& t : threads_) t.join();
  threads_.clear();
}

void DataLoader::start_epoch(int64_t epoch) {
  stop();
  epoch_ = epoch;
  order_ = epoch_order(epoch);
  slot_of_.resize(order_.size());
  for (size_t i = 0; i < order_.size(); ++i)
    slot_of_[i] = static_cast<int64_t>(i) * opt_.world_size + opt_.rank;
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = false;
    next_build_ = 0;
    next_out_ = 0;
    ready_.clear();
    error_ = nullptr;
  }
  for (int w = 0; w < opt_.num_workers; ++w) threads_.emplace_back([this] { worker(); });
}

std::optional<Batch> DataLoader::next() {
  KG_CHECK(epoch_ >= 0, "DataLoader::next called before start_epoch");
  std::unique_lock<std::mutex> lock(mu_);
  while (true) {
    if (next_out_ >= num_batches_) return std::nullopt;
    cv_.wait(lock, [&] { return error_ || ready_.count(next_out_) > 0; });
    if (error_) std::rethrow_exception(error_);
    Batch b = std::move(ready_[next_out_]);
    ready_.erase(next_out_);
    ++next_out_;
    cv_.notify_all();          // a prefetch slot is free
    if (b.size > 0) return b;  // every frame of this batch failed: skip it
  }
}

void DataLoader::worker() {
  // This thread only (Linux: nice is per thread). Raising it needs no privilege; a failure leaves the
  // priority.
  const auto tid = static_cast<id_t>(gettid());
  if (opt_.nice != 0) {
    errno = 0;
    const int cur = getpriority(PRIO_PROCESS, tid);
    if (errno == 0) setpriority(PRIO_PROCESS, tid, std::min(19, cur + opt_.nice));
  }
  errno = 0;
  const int now = getpriority(PRIO_PROCESS, tid);
  if (errno == 0) worker_nice_.store(now);
  while (true) {
    int64_t b;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [&] {
        return stop_ || next_build_ >= num_batches_ || next_build_ < next_out_ + opt_.prefetch_batches;
      });
      if (stop_ || next_build_ >= num_batches_) return;
      b = next_build_++;
    }
    try {
      Batch batch = make_batch(b);
      std::lock_guard<std::mutex> lock(mu_);
      ready_[b] = std::move(batch);
    } catch (...) {
      std::lock_guard<std::mutex> lock(mu_);
      if (!error_) error_ = std::current_exception();
    }
    cv_.notify_all();
  }
}

Batch DataLoader::make_batch(int64_t b) {
  const int64_t begin = b * opt_.batch_size;
  const int64_t end = std::min<int64_t>(begin + opt_.batch_size, static_cast<int64_t>(order_.size()));
  std::vector<Sample> samples;
  for (int64_t i = begin; i < end; ++i) {
    const auto slot = static_cast<uint64_t>(slot_of_[static_cast<size_t>(i)]);
    size_t pos = order_[static_cast<size_t>(i)];
    for (int attempt = 0; attempt <= opt_.max_retries; ++attempt) {
      Generator gen =
          Generator::derive(opt_.seed, {static_cast<uint64_t>(epoch_), slot, static_cast<uint64_t>(attempt)});
      if (attempt > 0) {
        // Substitute: a random frame of the same kind (real / synthetic) when the ratio is in use.
        const FrameId& bad = ds_->frame(pos);
        const auto& pool = opt_.real_ratio >= 0
                               ? (bad.synthetic() ? ds_->synthetic_indices() : ds_->real_indices())
                               : std::vector<size_t>{};
        pos = pool.empty() ? gen.randint(ds_->size()) : pool[gen.randint(pool.size())];
      }
      try {
        samples.push_back(ds_->load(ds_->frame(pos), gen, ds_->options().augment));
        break;
      } catch (const std::exception& e) {  // kg::Error, and OpenCV's on odd input
        bad_count_.fetch_add(1);
        const std::string key = ds_->frame(pos).rel();
        bool first = false;
        {
          std::lock_guard<std::mutex> lock(bad_mu_);
          first = bad_msgs_.emplace(key, e.what()).second;
        }
        if (first && opt_.report_bad_frames)
          std::fprintf(stderr, "kgpose data: skipping bad frame %s: %s\n", key.c_str(), e.what());
      }
    }
  }
  if (samples.empty()) return Batch{};
  return collate(std::move(samples));
}

std::vector<std::string> DataLoader::bad_frame_messages() const {
  std::lock_guard<std::mutex> lock(bad_mu_);
  std::vector<std::string> out;
  for (const auto& [k, v] : bad_msgs_) out.push_back(k + ": " + v);
  return out;
}

}  // namespace kg::data

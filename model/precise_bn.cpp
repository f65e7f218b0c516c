#include "model/precise_bn.h"

#include <algorithm>
#include <chrono>
#include <numeric>
#include <vector>

#include "core/autograd/grad_mode.h"
#include "core/check.h"
#include "core/ops/norm.h"
#include "core/random.h"
#include "data/sample.h"
#include "data/ycb_video.h"
#include "model/batch_tensors.h"
#include "model/net_factory.h"
#include "nn/batch_norm.h"
#include "nn/dropout.h"

namespace kg::model {

namespace {

// Dropout layers back in eval mode under a module in training mode.
void dropout_off(nn::Module& m) {
  for (const auto& [name, child] : m.named_children()) {
    if (dynamic_cast<nn::Dropout*>(child.get()) || dynamic_cast<nn::Dropout2d*>(child.get()))
      child->train(false);
    else
      dropout_off(*child);
  }
}

// Batch norms in training mode, dropout off (the statistics are those inference will see, and no dropout
// generator is drawn from); restores the momentum of every batch norm and the network's mode whatever
// happens.
class RecalibrationScope {
 public:
  explicit RecalibrationScope(nn::Module& m) : m_(m), was_training_(m.is_training()) {
    m_.train(true);
    dropout_off(m_);
  }
  ~RecalibrationScope() {
    nn::set_batch_norm_momentum_override(m_, -1.0);
    m_.train(was_training_);
  }
  RecalibrationScope(const RecalibrationScope&) = delete;
  RecalibrationScope& operator=(const RecalibrationScope&) = delete;

 private:
  nn::Module& m_;
  bool was_training_;
};

}  // namespace

PreciseBnResult recalibrate_batch_norm(nn::kgpose::KGposeNet& net, const Config& cfg,
                                       const std::string& split, int64_t batches, uint64_t seed) {
  KG_CHECK(batches >= 1, "recalibrate_batch_norm: expected batches >= 1, got ", batches);
  const auto t0 = std::chrono::steady_clock::now();
  const data::YcbVideoDataset ds(dataset_options(cfg, split, false));
  KG_CHECK(ds.size() > 0, "recalibrate_batch_norm: split '", split, "' has no frames");
  const auto B = static_cast<size_t>(std::max<int64_t>(1, cfg.train.batch_size));
  // A seeded permutation of the split, repeated as often as the batches need.
  Generator gen(seed);
  std::vector<int64_t> order(ds.size());
  std::iota(order.begin(), order.end(), int64_t{0});
  shuffle(order.begin(), order.end(), gen);  // randperm's draws

  PreciseBnResult r;
  RecalibrationScope scope(net);
  NoGradGuard ng;
  // Local statistics even inside a data-parallel run (no collectives: the trainer calls this on rank 0 only).
  nn::BatchNormStatReducerScope local(net, nullptr);
  size_t next = 0;
  for (int64_t k = 0; k < batches; ++k) {
    std::vector<data::Sample> samples;
    // A frame the dataset cannot load (too few valid depth pixels, a broken file) is skipped, as the training
    // loader skips it; when no frame of the split loads, the last error is reported.
    size_t failures_in_a_row = 0;
    while (samples.size() < B) {
      const auto i = static_cast<size_t>(order[next++ % order.size()]);
      try {
        samples.push_back(ds.get(i, seed, 0));
        failures_in_a_row = 0;
      } catch (const std::exception& e) {
        r.skipped += 1;
        KG_CHECK(++failures_in_a_row < order.size(), "recalibrate_batch_norm: no frame of split '", split,
                 "' could be loaded; the last error: ", e.what());
      }
    }
    const BatchTensors bt = batch_to_tensors(data::collate(std::move(samples)));
    nn::set_batch_norm_momentum_override(net, 1.0 / static_cast<double>(k + 1));
    net.forward(bt.inputs);
    r.batches += 1;
    r.frames += static_cast<int64_t>(B);
  }
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

}  // namespace kg::model

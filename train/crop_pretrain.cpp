// Encoder-only pretraining on ground-truth object crops (see crop_pretrain.h).
#include "train/crop_pretrain.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <string>

#include "core/autograd/grad_mode.h"
#include "core/check.h"
#include "core/ops.h"
#include "core/parallel.h"
#include "train/adamw.h"

namespace kg::train {

namespace {

AdamW crop_optimizer(const nn::kgpose::ObjectPoseEncoder& encoder, const model::TrainConfig& t) {
  AdamWOptions ao;
  ao.lr = t.object_encoder_lr > 0 ? t.object_encoder_lr : t.lr;
  ao.weight_decay = t.weight_decay;
  return AdamW(encoder.named_parameters(), ao);
}

// Mean crop losses over a window of steps.
struct CropLossWindow {
  double rot = 0, t = 0;
  int64_t n = 0;
  CropPretrainRecord take(int64_t step, double seconds) {
    const double d = static_cast<double>(std::max<int64_t>(n, 1));
    const CropPretrainRecord r{step, rot / d, t / d, seconds};
    rot = t = 0;
    n = 0;
    return r;
  }
};

// One step of the crop stream: step s's crops (Generator::derive(seed, {s})), loss, backward, AdamW.
void crop_step(const nn::kgpose::ObjectPoseEncoder& encoder, AdamW& opt,
               const std::vector<data::ObjectCrop>& crops, const ModelPointTable& table,
               const model::Config& cfg, uint64_t seed, int64_t s, CropLossWindow& window) {
  const model::TrainConfig& t = cfg.train;
  Generator gen = Generator::derive(seed, {static_cast<uint64_t>(s)});
  const data::CropBatch cb =
      data::sample_object_crops(crops, t.object_crops, t.object_crop_points, gen, t.object_crop_cut);
  std::map<std::string, double> terms;
  opt.zero_grad();
  const Tensor loss = object_crop_loss(encoder, cb, table, cfg.data.symmetric_ids, t.mu, terms);
  KG_CHECK(std::isfinite(loss.item()), "object crop pretraining: non-finite loss ", loss.item(), " at step ",
           s);
  loss.backward();
  opt.step();
  window.rot += terms["crop_rot"];
  window.t += terms.count("crop_t") ? terms["crop_t"] : 0.0;
  ++window.n;
}

}  // namespace

std::vector<CropPretrainRecord> pretrain_object_encoder(
    const nn::kgpose::ObjectPoseEncoder& encoder, const std::vector<data::ObjectCrop>& crops,
    const ModelPointTable& table, const model::Config& cfg, uint64_t seed, int64_t every,
    const std::function<void(const CropPretrainRecord&)>& on_record) {
  const model::TrainConfig& t = cfg.train;
  KG_CHECK(!crops.empty(), "object crop pretraining: no object crops");
  KG_CHECK(every >= 1, "object crop pretraining: the record interval must be >= 1, got ", every);
  AdamW opt = crop_optimizer(encoder, t);
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<CropPretrainRecord> out;
  CropLossWindow window;
  const double budget = t.max_minutes > 0 ? t.max_minutes * 60.0 * kCropPretrainTimeShare : 0.0;
  const int64_t S = t.object_crop_pretrain_steps;
  for (int64_t s = 1; s <= S; ++s) {
    crop_step(encoder, opt, crops, table, cfg, seed, s, window);
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const bool out_of_time = budget > 0 && secs >= budget;
    if (s % every == 0 || s == S || out_of_time) {
      out.push_back(window.take(s, secs));
      if (on_record) on_record(out.back());
    }
    if (out_of_time) break;
  }
  return out;
}

double crop_rotation_error(nn::kgpose::ObjectPoseEncoder& encoder, const std::vector<data::ObjectCrop>& crops,
                           const std::vector<int64_t>& symmetric_ids) {
  // Eval mode for the measurement, the caller's mode back afterwards (also when it throws).
  struct ModeRestore {
    nn::kgpose::ObjectPoseEncoder& e;
    bool was_training;
    ~ModeRestore() {
      if (was_training) e.train();
    }
  } restore{encoder, encoder.is_training()};
  encoder.eval();
  std::vector<double> angles;
  {
    NoGradGuard ng;
    for (const data::ObjectCrop& c : crops) {
      if (std::find(symmetric_ids.begin(), symmetric_ids.end(), c.cls) != symmetric_ids.end()) continue;
      const int64_t P = c.size();
      const Tensor R = encoder
                           .forward(from_vector<float>(c.points, {1, P, 9}),
                                    full({1, P}, static_cast<double>(c.cls), DType::i64))
                           .R.narrow(1, 0, 1)
                           .contiguous();
      const std::vector<float> r = R.to_vector<float>();
      double trace = 0;  // trace(R_pred^T R_gt)
      for (int i = 0; i < 9; ++i) trace += static_cast<double>(r[static_cast<size_t>(i)]) * c.R[i];
      angles.push_back(std::acos(std::clamp((trace - 1.0) / 2.0, -1.0, 1.0)) * 180.0 / M_PI);
    }
  }
  if (angles.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::nth_element(angles.begin(), angles.begin() + static_cast<std::ptrdiff_t>(angles.size() / 2),
                   angles.end());
  return angles[angles.size() / 2];
}

ConcurrentCropStream::ConcurrentCropStream(const nn::kgpose::ObjectPoseEncoder& source,
                                           std::vector<data::ObjectCrop> crops, const ModelPointTable& table,
                                           const model::Config& cfg, uint64_t seed, int threads,
                                           int64_t every)
    : crops_(std::move(crops)), table_(table), cfg_(cfg), seed_(seed), every_(every) {
  KG_CHECK(!crops_.empty(), "concurrent crop stream: no object crops");
  KG_CHECK(threads >= 1, "concurrent crop stream: threads must be >= 1, got ", threads);
  KG_CHECK(every >= 1, "concurrent crop stream: the record interval must be >= 1, got ", every);
  Generator unused(seed);
  encoder_ = std::make_unique<nn::kgpose::ObjectPoseEncoder>(source.options(), unused);
  {
    NoGradGuard ng;
    encoder_->load_state_dict(source.state_dict(), true, "the network's object encoder");
  }
  encoder_->train();
  thread_ = std::thread([this, threads] { run(threads); });
}

ConcurrentCropStream::~ConcurrentCropStream() { halt(); }

void ConcurrentCropStream::halt() {
  stop_ = true;
  resume_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void ConcurrentCropStream::run(int threads) {
  try {
    set_num_threads(threads);
    AdamW opt = crop_optimizer(*encoder_, cfg_.train);
    std::vector<double> base_lr;
    for (const ParamGroup& g : opt.groups()) base_lr.push_back(g.lr);
    const auto t0 = std::chrono::steady_clock::now();
    CropLossWindow window;
    for (int64_t s = 1; !stop_; ++s) {
      std::unique_lock<std::mutex> lock(mutex_);
      resume_.wait(lock, [this] { return waiting_.load() == 0 || stop_.load(); });
      if (stop_) break;
      for (size_t g = 0; g < base_lr.size(); ++g) opt.groups()[g].lr = base_lr[g] * lr_scale_.load();
      crop_step(*encoder_, opt, crops_, table_, cfg_, seed_, s, window);
      lock.unlock();
      steps_ = s;
      if (s % every_ == 0) {
        const CropPretrainRecord r =
            window.take(s, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
        std::lock_guard<std::mutex> rl(records_mutex_);
        records_.push_back(r);
      }
    }
  } catch (...) {
    std::lock_guard<std::mutex> rl(records_mutex_);
    error_ = std::current_exception();
  }
}

void ConcurrentCropStream::sync_into(nn::kgpose::ObjectPoseEncoder& target) {
  {
    std::lock_guard<std::mutex> rl(records_mutex_);
    if (error_) std::rethrow_exception(error_);
  }
  // The thread waits before its next step while waiting_ > 0; resumed on every way out.
  struct Waiting {
    ConcurrentCropStream& s;
    explicit Waiting(ConcurrentCropStream& st) : s(st) { ++s.waiting_; }
    ~Waiting() {
      --s.waiting_;
      s.resume_.notify_all();
    }
  } waiting(*this);
  std::lock_guard<std::mutex> lock(mutex_);
  NoGradGuard ng;
  target.load_state_dict(encoder_->state_dict(), true, "the concurrent crop stream's encoder");  // copies
}

std::vector<CropPretrainRecord> ConcurrentCropStream::take_records() {
  std::lock_guard<std::mutex> rl(records_mutex_);
  std::vector<CropPretrainRecord> out;
  out.swap(records_);
  return out;
}

void ConcurrentCropStream::stop() {
  halt();
  if (error_) std::rethrow_exception(error_);
}

}  // namespace kg::train

// Encoder-only pretraining on ground-truth object crops (see crop_pretrain.h).
#include "train/crop_pretrain.h"

#include <algorithm>
#include <chrono>
#include <limits>
#include <cmath>
#include <map>
#include <string>

#include "core/autograd/grad_mode.h"
#include "core/check.h"
#include "core/ops.h"
#include "train/adamw.h"

namespace kg::train {

std::vector<CropPretrainRecord> pretrain_object_encoder(const nn::kgpose::ObjectPoseEncoder& encoder,
                                                        const std::vector<data::ObjectCrop>& crops,
                                                        const ModelPointTable& table, const Config& cfg,
                                                        uint64_t seed, int64_t every,
                                                        const std::function<void(const CropPretrainRecord&)>& on_record) {
  const TrainConfig& t = cfg.train;
  KG_CHECK(!crops.empty(), "object crop pretraining: no object crops");
  KG_CHECK(every >= 1, "object crop pretraining: the record interval must be >= 1, got ", every);
  AdamWOptions ao;
  ao.lr = t.object_encoder_lr > 0 ? t.object_encoder_lr : t.lr;
  ao.weight_decay = t.weight_decay;
  AdamW opt(encoder.named_parameters(), ao);
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<CropPretrainRecord> out;
  double rot_sum = 0, t_sum = 0;
  int64_t n = 0;
  const double budget = t.max_minutes > 0 ? t.max_minutes * 60.0 * kCropPretrainTimeShare : 0.0;
  const int64_t S = t.object_crop_pretrain_steps;
  for (int64_t s = 1; s <= S; ++s) {
    Generator gen = Generator::derive(seed, {static_cast<uint64_t>(s)});
    const data::CropBatch cb = data::sample_object_crops(crops, t.object_crops, t.object_crop_points, gen);
    std::map<std::string, double> terms;
    opt.zero_grad();
    const Tensor loss = object_crop_loss(encoder, cb, table, cfg.data.symmetric_ids, t.mu, terms);
    KG_CHECK(std::isfinite(loss.item()), "object crop pretraining: non-finite loss ", loss.item(), " at step ", s);
    loss.backward();
    opt.step();
    rot_sum += terms["crop_rot"];
    t_sum += terms.count("crop_t") ? terms["crop_t"] : 0.0;
    ++n;
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const bool out_of_time = budget > 0 && secs >= budget;
    if (s % every == 0 || s == S || out_of_time) {
      out.push_back({s, rot_sum / static_cast<double>(n), t_sum / static_cast<double>(n), secs});
      if (on_record) on_record(out.back());
      rot_sum = t_sum = 0;
      n = 0;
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
      const Tensor R = encoder.forward(from_vector<float>(c.points, {1, P, 9}), full({1, P}, static_cast<double>(c.cls), DType::i64))
                           .R.narrow(1, 0, 1)
                           .contiguous();
      const std::vector<float> r = R.to_vector<float>();
      double trace = 0;  // trace(R_pred^T R_gt)
      for (int i = 0; i < 9; ++i) trace += static_cast<double>(r[static_cast<size_t>(i)]) * c.R[i];
      angles.push_back(std::acos(std::clamp((trace - 1.0) / 2.0, -1.0, 1.0)) * 180.0 / M_PI);
    }
  }
  if (angles.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::nth_element(angles.begin(), angles.begin() + static_cast<std::ptrdiff_t>(angles.size() / 2), angles.end());
  return angles[angles.size() / 2];
}

}  // namespace kg::train

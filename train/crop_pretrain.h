// Stage one of the object-crop side stream (train.object_crop_pretrain_steps; docs/decisions.md "Object
// crops"): the object encoder alone on ground-truth crops of the training split, with an AdamW of its own at a
// constant lr, before the network's first step. A crop step costs a few per cent of a network step, so the
// encoder sees in minutes the hundreds of thousands of objects that orientation takes to learn.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include "data/object_crops.h"
#include "nn/kgpose/object_encoder.h"
#include "train/config.h"
#include "train/pose_loss.h"

namespace kg::train {

/// The share of train.max_minutes the crop stage may take at most (a guard for a slow machine: the stage is
/// sized by train.object_crop_pretrain_steps).
inline constexpr double kCropPretrainTimeShare = 0.5;

/// Loss of the crop stream over a window of steps.
struct CropPretrainRecord {
  int64_t step = 0;          ///< last step of the window
  double rot = 0, t = 0;     ///< mean "crop_rot" / "crop_t" over the window (t: 0 without a translation)
  double seconds = 0;        ///< since the start
};

/// Runs cfg.train.object_crop_pretrain_steps steps (fewer when train.max_minutes > 0 and the stage reaches
/// kCropPretrainTimeShare of it: a short time budget keeps time for the network) of cfg.train.object_crops
/// crops (object_crop_points points each) drawn from Generator::derive(seed, {step}) on `encoder` (in training
/// mode), lr object_encoder_lr (train.lr when 0), weight decay train.weight_decay, the loss of object_crop_loss
/// with train.mu. Returns one record per `every` steps (and one for the last), each also passed to on_record
/// when set. Throws kg::Error on empty crops or a non-finite loss (naming the step).
std::vector<CropPretrainRecord> pretrain_object_encoder(const nn::kgpose::ObjectPoseEncoder& encoder,
                                                        const std::vector<data::ObjectCrop>& crops,
                                                        const ModelPointTable& table, const Config& cfg,
                                                        uint64_t seed, int64_t every = 500,
                                                        const std::function<void(const CropPretrainRecord&)>& on_record = {});

/// The median angle (degrees) between the encoder's rotation and the truth over the crops whose class is not in
/// symmetric_ids, each crop encoded whole (all its points) in eval mode; NaN when there is none. The mode of
/// the encoder is restored.
double crop_rotation_error(nn::kgpose::ObjectPoseEncoder& encoder, const std::vector<data::ObjectCrop>& crops,
                           const std::vector<int64_t>& symmetric_ids);

}  // namespace kg::train

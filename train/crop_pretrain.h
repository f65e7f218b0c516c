// Stage one of the object-crop side stream (train.object_crop_pretrain_steps; docs/decisions.md "Object
// crops"): the object encoder alone on ground-truth crops of the training split, with an AdamW of its own at
// a constant lr, before the network's first step. A crop step costs a few per cent of a network step, so the
// encoder sees in minutes the hundreds of thousands of objects that orientation takes to learn.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "data/object_crops.h"
#include "model/config.h"
#include "nn/kgpose/object_encoder.h"
#include "train/pose_loss.h"

namespace kg::train {

/// The share of train.max_minutes the crop stage may take at most (a guard for a slow machine: the stage is
/// sized by train.object_crop_pretrain_steps).
inline constexpr double kCropPretrainTimeShare = 0.5;

/// Loss of the crop stream over a window of steps.
struct CropPretrainRecord {
  int64_t step = 0;       ///< last step of the window
  double rot = 0, t = 0;  ///< mean "crop_rot" / "crop_t" over the window (t: 0 without a translation)
  double seconds = 0;     ///< since the start
};

/// Runs cfg.train.object_crop_pretrain_steps steps (fewer when train.max_minutes > 0 and the stage reaches
/// kCropPretrainTimeShare of it: a short time budget keeps time for the network) of cfg.train.object_crops
/// crops (object_crop_points points each) drawn from Generator::derive(seed, {step}) on `encoder` (in
/// training mode), lr object_encoder_lr (train.lr when 0), weight decay train.weight_decay, the loss of
/// object_crop_loss with train.mu. Returns one record per `every` steps (and one for the last), each also
/// passed to on_record when set. Throws kg::Error on empty crops or a non-finite loss (naming the step).
std::vector<CropPretrainRecord> pretrain_object_encoder(
    const nn::kgpose::ObjectPoseEncoder& encoder, const std::vector<data::ObjectCrop>& crops,
    const ModelPointTable& table, const model::Config& cfg, uint64_t seed, int64_t every = 500,
    const std::function<void(const CropPretrainRecord&)>& on_record = {});

/// The median angle (degrees) between the encoder's rotation and the truth over the crops whose class is not
/// in symmetric_ids, each crop encoded whole (all its points) in eval mode; NaN when there is none. The mode
/// of the encoder is restored.
double crop_rotation_error(nn::kgpose::ObjectPoseEncoder& encoder, const std::vector<data::ObjectCrop>& crops,
                           const std::vector<int64_t>& symmetric_ids);

/// The crop stream on threads of its own beside the network's steps (train.object_crop_threads > 0; docs/
/// decisions.md "Object crops"): a copy of the encoder is trained on crops, as pretrain_object_encoder does,
/// until stop(); sync_into() copies its parameters into the network's encoder between two of its steps. In
/// the synthetic preset the encoder learns from the crops only (delta = 0), so the network's steps and the
/// crop steps are independent, and on a small machine two streams of one thread each do more work than one of
/// two threads (a crop step is too small to keep two threads busy).
class ConcurrentCropStream {
 public:
  /// Starts the thread: `threads` OpenMP threads for its own kernels, train.object_crops crops a step of
  /// object_crop_points points, lr object_encoder_lr (train.lr when 0), from `source`'s weights. Throws
  /// kg::Error on empty crops or threads < 1.
  ConcurrentCropStream(const nn::kgpose::ObjectPoseEncoder& source, std::vector<data::ObjectCrop> crops,
                       const ModelPointTable& table, const model::Config& cfg, uint64_t seed, int threads,
                       int64_t every = 500);
  /// Stops the thread (without rethrowing its error).
  ~ConcurrentCropStream();
  ConcurrentCropStream(const ConcurrentCropStream&) = delete;
  ConcurrentCropStream& operator=(const ConcurrentCropStream&) = delete;

  /// Copies the stream's current parameters into `target` (same options); rethrows the thread's error.
  void sync_into(nn::kgpose::ObjectPoseEncoder& target);
  /// The records completed since the last call (one per `every` steps).
  std::vector<CropPretrainRecord> take_records();
  /// Steps done so far.
  int64_t steps() const { return steps_.load(); }
  /// The lr of the following steps: object_encoder_lr times `scale` (1 at the start; the trainer passes the
  /// network's schedule once it is past its peak, so the encoder anneals with the network).
  void set_lr_scale(double scale) { lr_scale_ = scale; }
  /// Stops and joins the thread; rethrows its error (a non-finite loss names its step).
  void stop();

 private:
  void run(int threads);
  void halt();  // stops and joins the thread

  std::unique_ptr<nn::kgpose::ObjectPoseEncoder> encoder_;
  std::vector<data::ObjectCrop> crops_;
  const ModelPointTable& table_;
  const model::Config& cfg_;
  uint64_t seed_;
  int64_t every_;
  // The thread holds mutex_ for each step and waits on resume_ while sync_into() wants it (a plain mutex
  // re-taken at once by the thread would starve the network's side).
  std::mutex mutex_;
  std::condition_variable resume_;
  std::atomic<int> waiting_{0};
  std::mutex records_mutex_;  // records_ and error_
  std::vector<CropPretrainRecord> records_;
  std::exception_ptr error_;
  std::atomic<bool> stop_{false};
  std::atomic<int64_t> steps_{0};
  std::atomic<double> lr_scale_{1.0};
  std::thread thread_;
};

}  // namespace kg::train

// Running a trained KGposeNet over the frames of a dataset split: per-frame detections for scoring
// (trainer validation, kgpose_eval --checkpoint) and for the BOP CSV.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "data/ycb_video.h"
#include "eval/bop_csv.h"
#include "eval/pose_metrics.h"
#include "eval/scoring.h"
#include "nn/kgpose/kgpose_net.h"
#include "train/config.h"

namespace kg::eval {

struct ModelPredictOptions {
  int64_t max_frames = 0;  // 0: every frame of the split (else the first max_frames, in list order)
  int64_t batch_size = 1;
  int64_t min_points = 1;  // PredictOptions::min_points
  bool progress = false;   // a progress line on stderr
};

struct SplitPredictions {
  std::vector<data::FrameId> ids;
  std::vector<FrameGt> gt;                               // ground truth per frame (meta order)
  std::vector<std::vector<PosePrediction>> predictions;  // detections per frame
  std::vector<double> seconds;                           // network + selection time per frame (batch time / B)
  ModelSet models;                                       // model points of the ground-truth classes
  /// Frames whose depth had too few valid pixels to preprocess (fewer than the dataset's min_valid_points
  /// after hole filling, or none): their ground-truth objects count as misses (predictions[i] empty, seconds 0).
  int64_t depth_failures = 0;
  std::vector<std::string> depth_failure_messages;  // one per such frame, naming its depth file
  int64_t nonfinite_dropped = 0;  // detections with a non-finite R or t (left out of predictions)
};

/// Puts net in eval mode (restoring its previous mode on return), runs it without autograd on `split` of the
/// config's dataset (data.root, the config's preprocessing, no augmentation) and returns the detections.
/// Throws kg::Error naming the file of a bad frame.
SplitPredictions predict_split(nn::kgpose::KGposeNet& net, const train::Config& cfg, const std::string& split,
                               const ModelPredictOptions& opt = {});

/// A detection in the scoring layout (metres). Throws kg::Error when R or t is not finite.
PosePrediction to_pose_prediction(const nn::kgpose::DetectedPose& d);

/// The detections as BOP results rows (scene_id = sequence, im_id = frame, t in mm, time = seconds[i]).
/// Throws kg::Error for a synthetic frame id (BOP rows need data/NNNN frames).
std::vector<BopEstimate> to_bop_rows(const SplitPredictions& p);

/// predict_split + evaluate_frames (YCB symmetric set from cfg.data.symmetric_ids).
EvalSummary evaluate_model(nn::kgpose::KGposeNet& net, const train::Config& cfg, const std::string& split,
                           const ModelPredictOptions& opt = {});

}  // namespace kg::eval

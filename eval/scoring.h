// Scoring frames: match each ground-truth object to its best prediction and compute ADD / ADD-S in parallel.
// This is the in-memory entry point (the trainer's validation calls it); kgpose_eval feeds it from a BOP CSV.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "eval/pose_metrics.h"

namespace kg::eval {

struct GtObject {
  int class_id = 0;  // 1..21
  Pose pose;         // object→camera, metres
};

/// The ground truth of one frame, objects in the meta file's instance order.
struct FrameGt {
  std::string frame;  // "0048/000001"
  std::vector<GtObject> objects;
};

struct PosePrediction {
  int class_id = 0;    // 1..21
  Pose pose;           // object→camera, metres
  double score = 1.0;  // only the order matters
};

/// Model points by class id; classes present in the ground truth must be present here.
using ModelSet = std::map<int, ModelPoints>;

/// One InstanceScore per ground-truth object, frame by frame in input order. predictions[i] belongs to gt[i]
/// (same length). A ground-truth object takes the highest-scoring prediction of its class in its frame (ties:
/// the first); none → a miss (distances ∞). Predictions of classes absent from the frame's ground truth are
/// ignored, as in the YCB-Video protocol (it has no false-positive term). YCB-Video has at most one instance
/// of a class per frame; if a frame lists a class twice, both instances are scored against the same best
/// prediction. Runs on kg::parallel_for over instances. Throws kg::Error when the lengths differ or a
/// ground-truth class has no model in `models`.
std::vector<InstanceScore> score_frames(const std::vector<FrameGt>& gt,
                                        const std::vector<std::vector<PosePrediction>>& predictions,
                                        const ModelSet& models);

/// score_frames followed by summarize.
EvalSummary evaluate_frames(const std::vector<FrameGt>& gt,
                            const std::vector<std::vector<PosePrediction>>& predictions,
                            const ModelSet& models, SymmetricSet set = SymmetricSet::ycb);

}  // namespace kg::eval

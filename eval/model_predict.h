// Running a trained KGposeNet over the frames of a dataset split: per-frame detections for scoring
// (trainer validation, kgpose_eval --checkpoint) and for the BOP CSV.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "data/ycb_video.h"
#include "eval/bop_csv.h"
#include "eval/icp.h"
#include "eval/pose_metrics.h"
#include "eval/scoring.h"
#include "model/config.h"
#include "nn/kgpose/kgpose_net.h"

namespace kg::eval {

struct ModelPredictOptions {
  int64_t max_frames = 0;  // 0: every frame of the split (else the first max_frames, in list order)
  int64_t batch_size = 1;
  int64_t min_points = 1;  // PredictOptions::min_points
  bool progress = false;   // a progress line on stderr
  /// Oracle diagnostic (not an inference mode): the pose branch and the selection use the ground-truth labels
  /// of the sampled points instead of the predicted segmentation, so the pose heads are scored apart from it.
  bool gt_segments = false;
};

struct SplitPredictions {
  std::vector<data::FrameId> ids;
  std::vector<FrameGt> gt;                               // ground truth per frame (meta order)
  std::vector<std::vector<PosePrediction>> predictions;  // detections per frame
  std::vector<double> seconds;  // network + selection time per frame (batch time / B)
  ModelSet models;              // model points of the ground-truth classes
  /// Frames whose depth had too few valid pixels to preprocess (fewer than the dataset's min_valid_points
  /// after hole filling, or none): their ground-truth objects count as misses (predictions[i] empty, seconds
  /// 0).
  int64_t depth_failures = 0;
  std::vector<std::string> depth_failure_messages;  // one per such frame, naming its depth file
  int64_t nonfinite_dropped = 0;  // detections with a non-finite R or t (left out of predictions)
  int64_t unrefined = 0;          // with ICP on: detections of classes without model points (kept unrefined)
  /// The network's keypoint offsets against the targets over the points of each ground-truth class
  /// (accumulate_keypoint_offsets; frames that failed to preprocess are not in it).
  std::map<int, KeypointOffsetStats> kp_offsets;
  /// The network's point segmentation (argmax of its logits) against the sampled points' true labels.
  SegmentationStats segmentation;
  /// With model.pixel_seg_head: its segmentation of every pixel against the label image.
  SegmentationStats pixel_segmentation;
};

/// Puts net in eval mode (restoring its previous mode on return), runs it without autograd on `split` of the
/// config's dataset (data.root, the config's preprocessing, no augmentation) and returns the detections.
/// Throws kg::Error naming the file of a bad frame.
SplitPredictions predict_split(nn::kgpose::KGposeNet& net, const model::Config& cfg, const std::string& split,
                               const ModelPredictOptions& opt = {});

/// Adds ‖predicted − true offset‖ (cm) of every keypoint at every point with a ground-truth label > 0 to that
/// class's entry of by_class (points count once per point). pred: the network's kp_offsets (B, K, N, 3),
/// point − keypoint; truth: BatchTargets::kp_offsets of the same shape; labels: the ground-truth (B, N) i64
/// labels. Throws kg::Error naming the shapes when they do not fit together.
void accumulate_keypoint_offsets(const Tensor& pred, const Tensor& truth, const Tensor& labels,
                                 std::map<int, KeypointOffsetStats>& by_class);

/// Adds every point of a batch to `seg`: true label (labels, (B, N) i64) against the argmax over classes of
/// seg_logits (B, C, N); sets seg.num_classes = C when seg is empty. Throws kg::Error naming the shapes when
/// they do not fit together.
void accumulate_segmentation(const Tensor& seg_logits, const Tensor& labels, SegmentationStats& seg);

/// A detection in the scoring layout (metres). Throws kg::Error when R or t is not finite.
PosePrediction to_pose_prediction(const nn::kgpose::DetectedPose& d);

/// The ICP refinement the config asks for (eval.icp_iterations, eval.icp_max_distance; the rest IcpOptions'
/// defaults).
IcpOptions icp_options(const model::Config& cfg);

/// The model points of every class in [1, num_classes) that has ROOT/models/<class>/points.xyz (or, with a
/// BOP table in `paths`, models/obj_NNNNNN.ply), for the ICP refinement (a detected class without one keeps
/// its pose). Throws kg::Error naming the folder
/// when there is none, or a bad points file.
ModelSet icp_model_set(const std::filesystem::path& root, int64_t num_classes, int64_t iterations);
ModelSet icp_model_set(const data::ModelPaths& paths, int64_t num_classes, int64_t iterations);

/// The detections as BOP results rows (scene_id = sequence, im_id = frame, t in mm, time = seconds[i]).
/// Throws kg::Error for a synthetic frame id (BOP rows need data/NNNN frames).
std::vector<BopEstimate> to_bop_rows(const SplitPredictions& p);

/// predict_split + evaluate_frames (YCB symmetric set from cfg.data.symmetric_ids) + add_keypoint_offsets.
EvalSummary evaluate_model(nn::kgpose::KGposeNet& net, const model::Config& cfg, const std::string& split,
                           const ModelPredictOptions& opt = {});

}  // namespace kg::eval

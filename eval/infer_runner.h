// Single-frame inference on a raw RGB-D frame: preprocess (eval/frame_preprocess.h) -> network forward ->
// per-object selection (nn::kgpose::select_detections), each stage timed; the JSON record and the overlay
// image of kgpose_infer. Used by kgpose_infer and the latency bench (tests/bench/bench_infer.cpp).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <opencv2/core/mat.hpp>

#include "eval/frame_preprocess.h"
#include "eval/icp.h"
#include "eval/scoring.h"
#include "model/config.h"
#include "nn/kgpose/kgpose_net.h"

namespace kg::eval {

/// Wall-clock seconds of each stage of one frame.
struct InferTimes {
  double preprocess = 0;  // resize, hole filling, normals, sampling, neighbour tables, tensors
  double network = 0;     // KGposeNet::forward (no autograd)
  double selection = 0;   // softmax, per-class candidate selection
  double refine = 0;      // ICP refinement (eval.icp_iterations > 0), else 0
};

struct InferResult {
  std::vector<nn::kgpose::DetectedPose> detections;  // by class id
  InferTimes times;
  double input_scale = 1;          // resize factor applied to the images
  int64_t valid_depth_pixels = 0;  // before hole filling, at the network's input size
  int64_t filled_depth_pixels = 0;
  double median_depth_m = 0;  // of the frame's valid pixels (depth / depth_scale), NaN when none
  std::string depth_warning;  // set when that median is implausible (data::depth_scale_warning)
  int64_t unrefined = 0;      // with ICP on: detections of classes without model points (kept unrefined)
};

/// Dataset options of the model's config for a frame of width x height: the config's preprocessing with the
/// resize factor that fits the image onto the network input (fit_input_scale, `what` names the file in its
/// error) and neighbour searches on all compute threads (single frame: nothing else runs in parallel).
data::DatasetOptions infer_dataset_options(const model::Config& cfg, int width, int height,
                                           const std::string& what);

/// Runs the whole chain on one frame. net must be in eval mode; opt from infer_dataset_options (or built
/// alike: opt.input_scale must map the images onto the network's input size); seed drives the point sampling.
/// With icp.iterations > 0 each pose is refined on its segment's depth points (refine_detections; icp_models
/// must hold every class the network can report). Throws kg::Error naming the depth file when it has too few
/// valid pixels, and the network's shape errors.
InferResult infer_frame(const nn::kgpose::KGposeNet& net, const RgbdImages& images, const Eigen::Matrix3d& K,
                        double depth_scale, const data::DatasetOptions& opt,
                        const nn::kgpose::PredictOptions& popt = {}, uint64_t seed = 0,
                        const IcpOptions& icp = {}, const ModelSet& icp_models = {});

/// {"class_id", "name", "score", "num_points", "R" (3 rows, object->camera), "t" (metres)} per detection.
nlohmann::ordered_json detections_json(const std::vector<nn::kgpose::DetectedPose>& detections);

/// The colour image upscaled to at least 640 pixels wide (draw_pose_panel) with each detection drawn in its
/// class colour: the 3D box, axes, name and score when `models` has the class, else the class's model
/// keypoints (kps (C, K, 3) f32 as KGposeNet::model_keypoints()) as circles and its name. K: intrinsics of
/// `rgb`.
cv::Mat draw_detections(const cv::Mat& rgb, const Eigen::Matrix3d& K,
                        const std::vector<nn::kgpose::DetectedPose>& detections, const ModelSet& models,
                        const Tensor& kps);

}  // namespace kg::eval

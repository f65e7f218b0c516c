// Single-frame inference: timed stages, JSON record, overlay drawing.
#include "eval/infer_runner.h"

#include <chrono>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "core/autograd/grad_mode.h"
#include "core/check.h"
#include "core/parallel.h"
#include "data/pointcloud.h"
#include "data/sample.h"
#include "data/ycb_classes.h"
#include "eval/detection.h"
#include "eval/overlay.h"
#include "model/batch_tensors.h"
#include "model/net_factory.h"
#include "nn/kgpose/kgpose_net.h"

namespace kg::eval {

namespace {

double since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Pixel of a camera-frame point, or false when it is behind the camera or not finite.
bool project(const Eigen::Matrix3d& K, const Eigen::Vector3d& x, cv::Point& px) {
  if (!x.allFinite() || x.z() <= 1e-3) return false;
  const Eigen::Vector3d uvw = K * x;
  px = cv::Point(static_cast<int>(std::lround(uvw.x() / uvw.z())),
                 static_cast<int>(std::lround(uvw.y() / uvw.z())));
  return true;
}

}  // namespace

data::DatasetOptions infer_dataset_options(const model::Config& cfg, int width, int height,
                                           const std::string& what) {
  model::Config c = cfg;
  // dataset_options insists on a root; a single frame reads nothing from it.
  if (c.data.root.empty()) c.data.root = ".";
  data::DatasetOptions o = model::dataset_options(c, "", false);
  o.input_scale =
      fit_input_scale(width, height, cfg.data.image_width, cfg.data.image_height, cfg.data.input_scale, what);
  o.neighbours.threads = num_threads();
  return o;
}

InferResult infer_frame(const nn::kgpose::KGposeNet& net, const RgbdImages& images, const Eigen::Matrix3d& K,
                        double depth_scale, const data::DatasetOptions& opt,
                        const nn::kgpose::PredictOptions& popt, uint64_t seed, const IcpOptions& icp,
                        const ModelSet& icp_models) {
  InferResult r;
  r.input_scale = opt.input_scale;
  auto t0 = std::chrono::steady_clock::now();
  Generator gen = Generator::derive(seed, {0, 0});
  // Before preprocessing, whose error for a frame without usable depth carries the same warning.
  if (images.depth.type() == CV_16UC1 && depth_scale > 0) {
    r.median_depth_m = data::median_valid_depth(data::depth_to_metres(images.depth, depth_scale));
    r.depth_warning = data::depth_scale_warning(r.median_depth_m, depth_scale);
  }
  data::Sample s = preprocess_rgbd(images, K, depth_scale, opt, gen);
  r.valid_depth_pixels = s.valid_depth_pixels;
  r.filled_depth_pixels = s.filled_depth_pixels;
  std::vector<data::Sample> one;
  one.push_back(std::move(s));
  const data::Batch batch = data::collate(std::move(one));
  model::BatchTensors bt = model::batch_to_tensors(batch);
  bt.inputs.labels = Tensor();  // inference: the pose branch uses the predicted segmentation
  r.times.preprocess = since(t0);

  NoGradGuard ng;
  t0 = std::chrono::steady_clock::now();
  const nn::kgpose::KGposeOutputs out = net.forward(bt.inputs);
  r.times.network = since(t0);
  t0 = std::chrono::steady_clock::now();
  std::vector<std::vector<nn::kgpose::DetectedPose>> det = select_detections(out, popt);
  r.times.selection = since(t0);
  t0 = std::chrono::steady_clock::now();
  r.unrefined = refine_detections(det, bt.inputs, out.pose_labels, icp_models, icp);
  r.times.refine = since(t0);
  r.detections = std::move(det.at(0));
  return r;
}

nlohmann::ordered_json detections_json(const std::vector<nn::kgpose::DetectedPose>& detections) {
  nlohmann::ordered_json arr = nlohmann::ordered_json::array();
  for (const nn::kgpose::DetectedPose& d : detections) {
    nlohmann::ordered_json j;
    j["class_id"] = d.cls;
    j["name"] = (d.cls >= 1 && d.cls <= 21) ? std::string(data::ycb_class_name(static_cast<int>(d.cls)))
                                            : "class_" + std::to_string(d.cls);
    j["score"] = d.score;
    j["num_points"] = d.num_points;
    nlohmann::ordered_json R = nlohmann::ordered_json::array();
    for (size_t r = 0; r < 3; ++r) R.push_back({d.R[3 * r], d.R[3 * r + 1], d.R[3 * r + 2]});
    j["R"] = R;
    j["t"] = {d.t[0], d.t[1], d.t[2]};
    arr.push_back(j);
  }
  return arr;
}

cv::Mat draw_detections(const cv::Mat& rgb, const Eigen::Matrix3d& K,
                        const std::vector<nn::kgpose::DetectedPose>& detections, const ModelSet& models,
                        const Tensor& kps) {
  std::vector<PosePrediction> poses;
  for (const nn::kgpose::DetectedPose& d : detections) {
    PosePrediction p;
    p.class_id = static_cast<int>(d.cls);
    p.pose = pose_of(d);
    p.score = d.score;
    poses.push_back(p);
  }
  // Classes with model points: box, axes, name and score on the upscaled frame (draw_pose_panel skips the
  // rest).
  cv::Mat out = draw_pose_panel(rgb, K, poses, models, "");
  const Eigen::Matrix3d Ks = scale_intrinsics(K, upscale_factor(rgb.cols, 640));
  const Tensor k = kps.defined() ? kps.contiguous() : Tensor();
  for (const nn::kgpose::DetectedPose& d : detections) {
    if (models.count(static_cast<int>(d.cls)) > 0 || !k.defined() || k.dim() != 3 || d.cls >= k.size(0))
      continue;
    // The others: their model keypoints as circles and the name at the projected origin.
    const auto col = class_colour(static_cast<int>(d.cls));
    const cv::Scalar colour(col[0], col[1], col[2]);
    const Pose p = pose_of(d);
    const float* kp = k.data<float>() + d.cls * k.size(1) * 3;
    for (int64_t i = 0; i < k.size(1); ++i) {
      const Eigen::Vector3d m(kp[3 * i], kp[3 * i + 1], kp[3 * i + 2]);
      cv::Point px;
      if (project(Ks, p.R * m + p.t, px)) cv::circle(out, px, 5, colour, 2, cv::LINE_AA);
    }
    cv::Point c;
    if (project(Ks, p.t, c)) {
      const std::string name = (d.cls >= 1 && d.cls <= 21)
                                   ? std::string(data::ycb_class_name(static_cast<int>(d.cls)))
                                   : std::to_string(d.cls);
      cv::putText(out, name, c + cv::Point(6, -6), cv::FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv::LINE_AA);
    }
  }
  return out;
}

}  // namespace kg::eval

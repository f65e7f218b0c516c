// predict_split: the dataset's frames -> batches -> KGposeNet::predict -> detections per frame, with the
// frame's ground truth read from its meta.mat. The next batch is preprocessed on a worker thread while the
// network runs on the current one (preprocessing uses no OpenMP, the network does), so a split evaluates at
// about the network's speed.
#include "eval/model_predict.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <future>
#include <iostream>
#include <optional>
#include <set>

#include "core/autograd/grad_mode.h"
#include "core/check.h"
#include "core/ops.h"
#include "core/shape.h"
#include "data/sample.h"
#include "data/ycb_meta.h"
#include "eval/dataset_gt.h"
#include "eval/detection.h"
#include "eval/icp.h"
#include "model/batch_tensors.h"
#include "model/net_factory.h"

namespace kg::eval {

namespace {

// Restores the module's train/eval mode when the scope ends (also on an exception).
class ModeRestore {
 public:
  explicit ModeRestore(nn::Module& m) : m_(m), was_training_(m.is_training()) {}
  ~ModeRestore() { m_.train(was_training_); }
  ModeRestore(const ModeRestore&) = delete;
  ModeRestore& operator=(const ModeRestore&) = delete;

 private:
  nn::Module& m_;
  bool was_training_;
};

// YcbVideoDataset::load reports a depth map it cannot sample from with one of these phrases; those frames are
// scored as misses (a real sensor frame can be almost empty), every other error stops the evaluation.
bool is_depth_shortage(const std::string& msg) {
  return msg.find("valid pixels, fewer than min_valid_points") != std::string::npos ||
         msg.find("has no valid pixel") != std::string::npos;
}

struct LoadedBatch {
  std::vector<size_t> frames;  // positions in the split of the samples below
  std::vector<data::Sample> samples;
  std::vector<std::pair<size_t, std::string>> failures;  // depth shortages
};

LoadedBatch load_batch(const data::YcbVideoDataset& ds, size_t begin, size_t end, uint64_t seed) {
  LoadedBatch b;
  for (size_t i = begin; i < end; ++i) {
    try {
      b.samples.push_back(ds.get(i, seed, 0));
      b.frames.push_back(i);
    } catch (const Error& e) {
      if (!is_depth_shortage(e.what())) throw;
      b.failures.emplace_back(i, e.what());
    }
  }
  return b;
}

FrameGt read_frame_gt(const data::YcbVideoDataset& ds, const data::FrameId& id) {
  return frame_gt_of(ds.read_meta(id), id.short_name());
}

SymmetricSet symmetric_set_of(const model::Config& cfg) {
  std::vector<int64_t> ids = cfg.data.symmetric_ids;
  std::sort(ids.begin(), ids.end());
  if (ids == std::vector<int64_t>{13, 16, 19, 20, 21}) return SymmetricSet::ycb;
  if (ids == std::vector<int64_t>{1, 13, 14, 16, 18, 19, 20, 21}) return SymmetricSet::bop;
  KG_FAIL(
      "data.symmetric_ids: the evaluation supports the YCB-Video set [13, 16, 19, 20, 21] or BOP's ycbv set ",
      "[1, 13, 14, 16, 18, 19, 20, 21]; got a different list of ", ids.size(), " ids");
}

// One batch through the network (forward + select_detections, i.e. KGposeNet::predict, keeping the outputs
// for the keypoint-offset diagnostic) into `out`; returns the network + selection seconds.
double predict_batch(const nn::kgpose::KGposeNet& net, LoadedBatch&& lb,
                     const nn::kgpose::PredictOptions& popt, const IcpOptions& icp,
                     const ModelSet& icp_models, bool gt_segments, SplitPredictions& out) {
  const data::Batch batch = data::collate(std::move(lb.samples));
  model::BatchTensors bt = model::batch_to_tensors(batch);
  // Inference: the pose branch must use the predicted segmentation, never the label targets (unless the
  // ground-truth-segment oracle is asked for).
  if (!gt_segments) bt.inputs.labels = Tensor();
  const auto t0 = std::chrono::steady_clock::now();
  nn::kgpose::KGposeOutputs outputs;
  std::vector<std::vector<nn::kgpose::DetectedPose>> det;
  {
    NoGradGuard no_grad;
    outputs = net.forward(bt.inputs);
    det = nn::kgpose::select_detections(outputs, popt);
  }
  out.unrefined += refine_detections(det, bt.inputs, outputs.pose_labels, icp_models, icp);
  const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  KG_CHECK(det.size() == lb.frames.size(), "select_detections returned ", det.size(),
           " detection lists for a batch of ", lb.frames.size());
  accumulate_keypoint_offsets(outputs.kp_offsets, bt.targets.kp_offsets, bt.targets.labels, out.kp_offsets);
  accumulate_segmentation(outputs.seg_logits, bt.targets.labels, out.segmentation);
  if (outputs.pixel_seg_logits.defined() && bt.targets.pixel_labels.defined())
    accumulate_segmentation(outputs.pixel_seg_logits, bt.targets.pixel_labels, out.pixel_segmentation);
  for (size_t k = 0; k < lb.frames.size(); ++k) {
    const size_t i = lb.frames[k];
    out.seconds[i] = dt / static_cast<double>(lb.frames.size());
    for (const nn::kgpose::DetectedPose& d : det[k]) {
      bool finite = std::isfinite(d.score);
      for (double x : d.R) finite = finite && std::isfinite(x);
      for (double x : d.t) finite = finite && std::isfinite(x);
      if (!finite) {
        ++out.nonfinite_dropped;
        continue;
      }
      out.predictions[i].push_back(to_pose_prediction(d));
    }
  }
  return dt;
}

}  // namespace

void accumulate_segmentation(const Tensor& seg_logits, const Tensor& labels, SegmentationStats& seg) {
  KG_CHECK(seg_logits.defined() && labels.defined() && seg_logits.dim() == 3 && labels.dim() == 2 &&
               labels.size(0) == seg_logits.size(0) && labels.size(1) == seg_logits.size(2),
           "accumulate_segmentation: expected logits (B, C, N) and labels (B, N), got ",
           seg_logits.defined() ? shape_str(seg_logits.shape()) : std::string("none"), " and ",
           labels.defined() ? shape_str(labels.shape()) : std::string("none"));
  const int64_t C = seg_logits.size(1);
  if (seg.empty()) {
    seg.num_classes = C;
    seg.confusion.assign(static_cast<size_t>(C * C), 0);
  }
  KG_CHECK(seg.num_classes == C, "accumulate_segmentation: ", C, " classes in the logits, ", seg.num_classes,
           " in the accumulation");
  const std::vector<int64_t> pred = argmax(seg_logits, 1).to_vector<int64_t>();
  const std::vector<int64_t> truth = labels.to(DType::i64).to_vector<int64_t>();
  for (size_t i = 0; i < truth.size(); ++i) seg.add(truth[i], pred[i]);
}

void accumulate_keypoint_offsets(const Tensor& pred, const Tensor& truth, const Tensor& labels,
                                 std::map<int, KeypointOffsetStats>& by_class) {
  KG_CHECK(
      pred.defined() && truth.defined() && labels.defined() && pred.dim() == 4 && pred.size(3) == 3 &&
          pred.shape() == truth.shape() && labels.dim() == 2 && labels.size(0) == pred.size(0) &&
          labels.size(1) == pred.size(2),
      "accumulate_keypoint_offsets: expected predicted and true offsets (B, K, N, 3) and labels (B, N), got ",
      pred.defined() ? shape_str(pred.shape()) : std::string("none"), ", ",
      truth.defined() ? shape_str(truth.shape()) : std::string("none"), " and ",
      labels.defined() ? shape_str(labels.shape()) : std::string("none"));
  const int64_t B = pred.size(0), K = pred.size(1), N = pred.size(2);
  const Tensor p = pred.contiguous().to(DType::f32), t = truth.contiguous().to(DType::f32);
  const Tensor l = labels.contiguous();
  const float* pp = p.data<float>();
  const float* tp = t.data<float>();
  const int64_t* lp = l.data<int64_t>();
  for (int64_t b = 0; b < B; ++b) {
    for (int64_t n = 0; n < N; ++n) {
      const int64_t cls = lp[b * N + n];
      if (cls <= 0) continue;  // background
      KeypointOffsetStats& st = by_class[static_cast<int>(cls)];
      st.sum_cm.resize(static_cast<size_t>(K), 0.0);
      ++st.points;
      for (int64_t k = 0; k < K; ++k) {
        const int64_t at = ((b * K + k) * N + n) * 3;
        const double dx = pp[at] - tp[at], dy = pp[at + 1] - tp[at + 1], dz = pp[at + 2] - tp[at + 2];
        st.sum_cm[static_cast<size_t>(k)] += 100.0 * std::sqrt(dx * dx + dy * dy + dz * dz);
      }
    }
  }
}

PosePrediction to_pose_prediction(const nn::kgpose::DetectedPose& d) {
  PosePrediction p;
  p.class_id = static_cast<int>(d.cls);
  p.pose = pose_of(d);
  p.score = d.score;
  KG_CHECK(p.pose.R.allFinite() && p.pose.t.allFinite(), "detection of class ", d.cls,
           " has a non-finite rotation or translation");
  return p;
}

ModelSet icp_model_set(const std::filesystem::path& root, int64_t num_classes, int64_t iterations) {
  data::ModelPaths paths;
  paths.root = root;
  return icp_model_set(paths, num_classes, iterations);
}

ModelSet icp_model_set(const data::ModelPaths& paths, int64_t num_classes, int64_t iterations) {
  const std::filesystem::path& root = paths.root;
  std::vector<int> present;
  for (int c = 1; c < static_cast<int>(std::min<int64_t>(num_classes, 22)); ++c)
    if (std::filesystem::exists(paths.points(c))) present.push_back(c);
  KG_CHECK(!present.empty(), "ICP refinement (eval.icp_iterations = ", iterations,
           ") needs the objects' model points: ", "no ",
           (root / "models" / (paths.bop() ? "obj_NNNNNN.ply" : "<class>/points.xyz")).string(),
           " found (a dataset root with models/)");
  return load_model_set(paths, present);
}

IcpOptions icp_options(const model::Config& cfg) {
  IcpOptions o;
  o.iterations = cfg.eval.icp_iterations;
  o.max_distance = cfg.eval.icp_max_distance;
  return o;
}

std::vector<BopEstimate> to_bop_rows(const SplitPredictions& p) {
  KG_CHECK(p.ids.size() == p.predictions.size() && p.seconds.size() == p.ids.size(),
           "to_bop_rows: ids, predictions and seconds differ in length");
  std::vector<BopEstimate> rows;
  for (size_t i = 0; i < p.ids.size(); ++i) {
    const data::FrameId& id = p.ids[i];
    if (p.predictions[i].empty()) continue;
    KG_CHECK(
        !id.synthetic(), "frame ", id.short_name(),
        " is synthetic: BOP rows need real frames data/NNNN/NNNNNN (scene_id = sequence, im_id = frame)");
    for (const PosePrediction& d : p.predictions[i]) {
      BopEstimate e;
      e.scene_id = id.sequence;
      e.im_id = id.frame;
      e.obj_id = d.class_id;
      e.score = d.score;
      e.R = d.pose.R;
      e.t_mm = d.pose.t * 1000.0;
      e.time = p.seconds[i];
      rows.push_back(e);
    }
  }
  return rows;
}

SplitPredictions predict_split(nn::kgpose::KGposeNet& net, const model::Config& cfg, const std::string& split,
                               const ModelPredictOptions& opt) {
  KG_CHECK(opt.batch_size >= 1, "evaluation batch size must be >= 1, got ", opt.batch_size);
  KG_CHECK(opt.max_frames >= 0, "max_frames must be >= 0, got ", opt.max_frames);
  ModeRestore restore(net);
  net.eval();

  const data::YcbVideoDataset ds(model::dataset_options(cfg, split, false));
  size_t n = ds.size();
  if (opt.max_frames > 0) n = std::min(n, static_cast<size_t>(opt.max_frames));

  SplitPredictions out;
  out.ids.assign(ds.frames().begin(), ds.frames().begin() + static_cast<std::ptrdiff_t>(n));
  out.gt.reserve(n);
  std::set<int> classes;
  for (const data::FrameId& id : out.ids) {
    out.gt.push_back(read_frame_gt(ds, id));
    for (const GtObject& o : out.gt.back().objects) classes.insert(o.class_id);
  }
  for (int c : classes) {
    out.models.emplace(c, ModelPoints(ds.model(c).points, "model points of class " + std::to_string(c) +
                                                              " (" + ds.model(c).name + ")"));
  }
  out.predictions.assign(n, {});
  out.seconds.assign(n, 0.0);

  nn::kgpose::PredictOptions popt;
  popt.min_points = opt.min_points;
  popt.solver = nn::kgpose::parse_pose_solver(cfg.eval.pose_solver);
  popt.model_keypoints = net.model_keypoints();  // what KGposeNet::predict passes to the keypoint solver
  const IcpOptions icp = icp_options(cfg);
  // Every class with a model the network can report, not only those of the ground truth.
  const ModelSet icp_models =
      icp.iterations > 0 ? icp_model_set(ds.model_paths(), cfg.model.n_classes, icp.iterations) : ModelSet();
  const auto seed = static_cast<uint64_t>(cfg.train.seed);
  const auto B = static_cast<size_t>(opt.batch_size);
  const auto t_start = std::chrono::steady_clock::now();
  double net_seconds = 0;
  size_t done = 0;

  auto launch = [&](size_t begin) {
    const size_t end = std::min(n, begin + B);
    return std::async(std::launch::async,
                      [&ds, begin, end, seed] { return load_batch(ds, begin, end, seed); });
  };
  std::optional<std::future<LoadedBatch>> next;
  if (n > 0) next = launch(0);
  for (size_t begin = 0; begin < n; begin += B) {
    LoadedBatch lb = next->get();
    next.reset();
    if (begin + B < n) next = launch(begin + B);
    for (auto& [i, msg] : lb.failures) {
      ++out.depth_failures;
      out.depth_failure_messages.push_back(msg);
    }
    if (!lb.samples.empty())
      net_seconds += predict_batch(net, std::move(lb), popt, icp, icp_models, opt.gt_segments, out);
    done = std::min(n, begin + B);
    if (opt.progress) {
      const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
      std::fprintf(stderr, "\rpredict: %zu/%zu frames, network %.3f s/frame, %.1f s elapsed", done, n,
                   net_seconds / static_cast<double>(std::max<size_t>(1, done)), wall);
      if (done == n) std::fprintf(stderr, "\n");
      std::fflush(stderr);
    }
  }
  return out;
}

EvalSummary evaluate_model(nn::kgpose::KGposeNet& net, const model::Config& cfg, const std::string& split,
                           const ModelPredictOptions& opt) {
  const SymmetricSet set = symmetric_set_of(cfg);
  const SplitPredictions p = predict_split(net, cfg, split, opt);
  EvalSummary s = evaluate_frames(p.gt, p.predictions, p.models, set);
  add_keypoint_offsets(s, p.kp_offsets);
  add_segmentation(s, p.segmentation, p.pixel_segmentation);
  return s;
}

}  // namespace kg::eval

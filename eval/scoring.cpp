// Frame scoring: best-score matching per ground-truth object, then ADD / ADD-S over instances in parallel.
#include "eval/scoring.h"

#include "core/check.h"
#include "core/parallel.h"
#include "eval/orientation.h"
#include "eval/shape_symmetry.h"

namespace kg::eval {

namespace {

// The diagnostics beside ADD / ADD-S: translation and rotation errors, the latter also modulo the shape's
// symmetry, and the yaws about the true z axis.
void set_pose_errors(InstanceScore& s, const Pose& gt, const Pose& pred) {
  s.t_err = (pred.t - gt.t).norm();
  s.r_err_deg = rotation_error_deg(gt.R, pred.R);
  s.r_err_shape_deg = rotation_error_modulo_shape_deg(s.class_id, gt.R, pred.R);
  const YawPair yaw = yaw_about_true_z(gt.R, pred.R);
  s.yaw_true_deg = yaw.truth;
  s.yaw_pred_deg = yaw.pred;
}

}  // namespace

std::vector<InstanceScore> score_frames(const std::vector<FrameGt>& gt,
                                        const std::vector<std::vector<PosePrediction>>& predictions,
                                        const ModelSet& models) {
  KG_CHECK(gt.size() == predictions.size(), "score_frames: ", gt.size(), " ground-truth frames but ",
           predictions.size(), " prediction lists (expected one list per frame)");
  struct Job {
    const ModelPoints* model;
    const Pose* gt;
    const Pose* pred;  // nullptr: missed
  };
  std::vector<InstanceScore> out;
  std::vector<Job> jobs;
  for (size_t f = 0; f < gt.size(); ++f) {
    for (const GtObject& obj : gt[f].objects) {
      auto it = models.find(obj.class_id);
      KG_CHECK(it != models.end() && !it->second.empty(), "score_frames: no model points for class ",
               obj.class_id, " (frame ", gt[f].frame, ")");
      const PosePrediction* best = nullptr;
      for (const PosePrediction& p : predictions[f]) {
        if (p.class_id == obj.class_id && (best == nullptr || p.score > best->score)) best = &p;
      }
      InstanceScore s;
      s.class_id = obj.class_id;
      s.frame = gt[f].frame;
      s.found = best != nullptr;
      out.push_back(std::move(s));
      jobs.push_back({&it->second, &obj.pose, best ? &best->pose : nullptr});
    }
  }
  // A few instances per chunk: one ADD-S is ~N nearest-neighbour queries (N ≈ 2.6k), large enough to split.
  parallel_for(0, static_cast<int64_t>(jobs.size()), 4, [&](int64_t b, int64_t e) {
    for (int64_t i = b; i < e; ++i) {
      const Job& j = jobs[static_cast<size_t>(i)];
      if (j.pred == nullptr) continue;
      out[static_cast<size_t>(i)].add = pose_add(*j.model, *j.gt, *j.pred);
      out[static_cast<size_t>(i)].adds = pose_adds(*j.model, *j.gt, *j.pred);
      if (j.pred->t.allFinite() && j.pred->R.allFinite())
        set_pose_errors(out[static_cast<size_t>(i)], *j.gt, *j.pred);
    }
  });
  return out;
}

EvalSummary evaluate_frames(const std::vector<FrameGt>& gt,
                            const std::vector<std::vector<PosePrediction>>& predictions,
                            const ModelSet& models, SymmetricSet set) {
  return summarize(score_frames(gt, predictions, models), set);
}

}  // namespace kg::eval

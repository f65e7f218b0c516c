// BOP rows ↔ split frames: best-score selection per (image, object), split-aware reader options, GT as rows.
#include "eval/bop_predictions.h"

#include <map>
#include <set>

#include "core/check.h"

namespace kg::eval {

GroupedPredictions group_predictions(const std::vector<BopEstimate>& rows, const DatasetGt& gt) {
  GroupedPredictions out;
  out.per_frame.resize(gt.frames.size());
  out.rows = static_cast<int64_t>(rows.size());
  // (frame index, obj) → index into rows of the best estimate so far; ties keep the earlier row.
  std::map<std::pair<size_t, int>, size_t> best;
  std::map<size_t, double> times;
  for (size_t r = 0; r < rows.size(); ++r) {
    const BopEstimate& e = rows[r];
    const long f = gt.find(e.scene_id, e.im_id);
    KG_CHECK(f >= 0, "line ", e.line, ": image scene_id ", e.scene_id, " im_id ", e.im_id,
             " is not in the split ", gt.split_file);
    const auto key = std::make_pair(static_cast<size_t>(f), e.obj_id);
    auto [it, inserted] = best.try_emplace(key, r);
    if (!inserted) {
      ++out.lower_score_dropped;
      if (e.score > rows[it->second].score) it->second = r;
    }
    times.emplace(static_cast<size_t>(f), e.time);
  }
  for (const auto& [key, r] : best) {
    const BopEstimate& e = rows[r];
    PosePrediction p;
    p.class_id = e.obj_id;
    p.pose = to_pose(e);
    p.score = e.score;
    bool in_gt = false;
    for (const GtObject& o : gt.gt[key.first].objects) in_gt = in_gt || o.class_id == e.obj_id;
    if (!in_gt) ++out.not_in_gt;
    out.per_frame[key.first].push_back(p);
  }
  double sum = 0;
  for (const auto& [f, t] : times) {
    if (t >= 0) {
      sum += t;
      ++out.timed_images;
    }
  }
  if (out.timed_images > 0) out.mean_time = sum / static_cast<double>(out.timed_images);
  return out;
}

BopReadOptions read_options(const DatasetGt& gt, const std::string& split_name) {
  BopReadOptions opt;
  opt.image_known = [&gt](int scene_id, int im_id) { return gt.find(scene_id, im_id) >= 0; };
  opt.image_set_name = "split '" + split_name + "' (" + gt.split_file.string() + ", " +
                       std::to_string(gt.frames.size()) + " images; scene_id = sequence, im_id = frame)";
  return opt;
}

std::vector<BopEstimate> gt_as_bop(const DatasetGt& gt) {
  std::vector<BopEstimate> rows;
  for (size_t i = 0; i < gt.frames.size(); ++i) {
    for (const GtObject& o : gt.gt[i].objects) {
      BopEstimate e;
      e.scene_id = gt.frames[i].sequence;
      e.im_id = gt.frames[i].frame;
      e.obj_id = o.class_id;
      e.score = 1.0;
      e.R = o.pose.R;
      e.t_mm = o.pose.t * 1000.0;
      e.time = -1.0;
      rows.push_back(e);
    }
  }
  return rows;
}

}  // namespace kg::eval

// Per-point training targets from the ground-truth poses (facts.md §2.5 plus KGpose's per-point R, t).
#pragma once

#include <cstdint>
#include <vector>

#include "data/object_models.h"
#include "data/ycb_meta.h"

namespace kg::data {

/// Targets of one sample. I = max_instances slots in meta instance order (padding slots are zero, class 0);
/// N = number of sampled points. All float buffers row-major.
struct PoseTargets {
  int64_t num_instances = 0;         ///< objects in the frame (≤ I)
  std::vector<float> RTs;            ///< (I, 3, 4) object→camera [R|t], metres
  std::vector<int64_t> cls_ids;      ///< (I) class id, 0 in padding
  std::vector<float> kp_3ds;         ///< (I, 8, 3) keypoints in the camera frame, R·kp + t
  std::vector<float> ctr_3ds;        ///< (I, 3) corner-box centre in the camera frame
  std::vector<float> kp_targ_ofst;   ///< (N, 8, 3) point − keypoint for points of an object, else 0
  std::vector<float> ctr_targ_ofst;  ///< (N, 3) point − centre, same rule
  std::vector<int64_t> inst_idx;     ///< (N) instance slot of each point's object, −1 for background
  std::vector<float> point_R;        ///< (N, 3, 3) rotation of the point's object (0 for background)
  std::vector<float> point_t;        ///< (N, 3) translation of the point's object (0 for background)
};

/// Builds the targets. inst_models[i] is the model of meta instance i (same length as meta.cls_indexes);
/// points: (N, 3) camera-frame xyz (metres), `point_stride` floats apart (3 for packed xyz, 9 for the
/// (N, 9) feature rows); labels: (N) class id per point. A point belongs to instance i when its label equals
/// cls_indexes[i]; when a class appears twice the later instance wins, as in FFB6D (the known same-class
/// limitation). Throws kg::Error when the frame has more than max_instances objects or the model list does
/// not match the meta.
PoseTargets build_pose_targets(const YcbMeta& meta, const std::vector<const ObjectModel*>& inst_models,
                               const float* points, int point_stride, const int64_t* labels, int64_t n,
                               int max_instances = 22);

/// Convenience overload taking the models from a loaded set (points packed (N, 3)).
PoseTargets build_pose_targets(const YcbMeta& meta, const ObjectModelSet& models, const float* points,
                               const int64_t* labels, int64_t n, int max_instances = 22);

}  // namespace kg::data

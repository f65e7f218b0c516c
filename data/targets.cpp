// Keypoint / centre offsets (FFB6D sign: point − keypoint) and per-point object poses.
#include "data/targets.h"

#include "core/check.h"

namespace kg::data {

PoseTargets build_pose_targets(const YcbMeta& meta, const ObjectModelSet& models, const float* points,
                               const int64_t* labels, int64_t n, int max_instances) {
  std::vector<const ObjectModel*> ms;
  for (int c : meta.cls_indexes) ms.push_back(&models.get(c));
  return build_pose_targets(meta, ms, points, 3, labels, n, max_instances);
}

PoseTargets build_pose_targets(const YcbMeta& meta, const std::vector<const ObjectModel*>& inst_models,
                               const float* points, int point_stride, const int64_t* labels, int64_t n,
                               int max_instances) {
  const int64_t ni = static_cast<int64_t>(meta.cls_indexes.size());
  KG_CHECK(inst_models.size() == meta.cls_indexes.size() && meta.poses.size() == meta.cls_indexes.size(),
           "build_pose_targets: ", inst_models.size(), " models and ", meta.poses.size(), " poses for ", ni,
           " objects");
  KG_CHECK(ni <= max_instances, "frame has ", ni, " objects, more than the ", max_instances,
           " instance slots");
  const auto I = static_cast<size_t>(max_instances);
  const auto N = static_cast<size_t>(n);
  PoseTargets t;
  t.num_instances = ni;
  t.RTs.assign(I * 12, 0.f);
  t.cls_ids.assign(I, 0);
  t.kp_3ds.assign(I * 24, 0.f);
  t.ctr_3ds.assign(I * 3, 0.f);
  t.kp_targ_ofst.assign(N * 24, 0.f);
  t.ctr_targ_ofst.assign(N * 3, 0.f);
  t.inst_idx.assign(N, -1);
  t.point_R.assign(N * 9, 0.f);
  t.point_t.assign(N * 3, 0.f);

  // class id -> last instance slot with that class (FFB6D overwrites earlier instances of a class).
  std::vector<int> slot_of_class(32, -1);
  for (int64_t i = 0; i < ni; ++i) {
    const int cls = meta.cls_indexes[static_cast<size_t>(i)];
    KG_CHECK(
        inst_models[static_cast<size_t>(i)] != nullptr && inst_models[static_cast<size_t>(i)]->cls == cls,
        "build_pose_targets: model of instance ", i, " is not class ", cls);
    const ObjectModel& m = *inst_models[static_cast<size_t>(i)];
    const Pose34& P = meta.poses[static_cast<size_t>(i)];
    const Eigen::Matrix3d R = P.leftCols<3>();
    const Eigen::Vector3d tr = P.col(3);
    const auto si = static_cast<size_t>(i);
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) t.RTs[si * 12 + r * 4 + c] = static_cast<float>(P(r, c));
    t.cls_ids[si] = cls;
    for (int k = 0; k < 8; ++k) {
      const Eigen::Vector3d kp = R * m.keypoints.row(k).transpose() + tr;
      for (int c = 0; c < 3; ++c) t.kp_3ds[si * 24 + k * 3 + c] = static_cast<float>(kp[c]);
    }
    const Eigen::Vector3d ctr = R * m.center + tr;
    for (int c = 0; c < 3; ++c) t.ctr_3ds[si * 3 + c] = static_cast<float>(ctr[c]);
    slot_of_class[static_cast<size_t>(cls)] = static_cast<int>(i);
  }
  for (size_t p = 0; p < N; ++p) {
    const int64_t lab = labels[p];
    if (lab <= 0 || lab >= 32) continue;
    const int s = slot_of_class[static_cast<size_t>(lab)];
    if (s < 0) continue;  // a labelled pixel of an object missing from the meta gets no target
    const auto ss = static_cast<size_t>(s);
    t.inst_idx[p] = s;
    const float* x = points + static_cast<size_t>(point_stride) * p;
    for (int k = 0; k < 8; ++k)
      for (int c = 0; c < 3; ++c) t.kp_targ_ofst[p * 24 + k * 3 + c] = x[c] - t.kp_3ds[ss * 24 + k * 3 + c];
    for (int c = 0; c < 3; ++c) t.ctr_targ_ofst[p * 3 + c] = x[c] - t.ctr_3ds[ss * 3 + c];
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) t.point_R[p * 9 + r * 3 + c] = t.RTs[ss * 12 + r * 4 + c];
      t.point_t[p * 3 + r] = t.RTs[ss * 12 + r * 4 + 3];
    }
  }
  return t;
}

}  // namespace kg::data

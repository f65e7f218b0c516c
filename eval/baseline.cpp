// Centroid baseline: read label + depth + meta (for K and factor_depth), average the camera-frame points of
// each label, identity rotation.
#include "eval/baseline.h"

#include <chrono>
#include <map>

#include "data/image_io.h"
#include "data/pointcloud.h"
#include "data/ycb_meta.h"
#include "data/ycb_split.h"
#include "eval/dataset_gt.h"

namespace kg::eval {

std::vector<BopEstimate> centroid_baseline(const std::filesystem::path& root, const std::string& split,
                                           const IcpOptions& icp) {
  const std::vector<data::FrameId> ids = data::read_split_list(data::resolve_split(root, split));
  std::vector<BopEstimate> out;
  ModelSet models;  // loaded as classes appear, for the ICP refinement
  for (const data::FrameId& id : ids) {
    const auto t0 = std::chrono::steady_clock::now();
    const data::FramePaths p = data::frame_paths(root, id);
    const data::YcbMeta meta = data::read_ycb_meta(p.meta);
    const cv::Mat label = data::read_label_png(p.label);
    const cv::Mat depth =
        data::depth_to_metres(data::read_depth_png(p.depth, {label.cols, label.rows}), meta.factor_depth);
    const cv::Mat xyz = data::backproject(depth, meta.K);
    std::map<int, std::pair<Eigen::Vector3d, int64_t>> acc;  // class -> (sum, count)
    std::map<int, std::vector<Eigen::Vector3d>> points;      // class -> its pixels (with ICP only)
    for (int v = 0; v < label.rows; ++v)
      for (int u = 0; u < label.cols; ++u) {
        const int c = label.at<uint8_t>(v, u);
        const cv::Vec3f q = xyz.at<cv::Vec3f>(v, u);
        if (c == 0 || q[2] <= 1e-6f) continue;
        auto& [s, n] = acc.try_emplace(c, Eigen::Vector3d::Zero(), 0).first->second;
        s += Eigen::Vector3d(q[0], q[1], q[2]);
        ++n;
        if (icp.iterations > 0) points[c].emplace_back(q[0], q[1], q[2]);
      }
    std::map<int, Pose> refined;
    if (icp.iterations > 0) {
      for (const auto& [c, sn] : acc) {
        if (models.count(c) == 0) models.merge(load_model_set(root, {c}));
        Pose start;
        start.t = sn.first / static_cast<double>(sn.second);
        refined[c] = refine_icp(models.at(c), points[c], start, icp).pose;
      }
    }
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    for (const auto& [c, sn] : acc) {
      BopEstimate e;
      e.scene_id = id.sequence < 0 ? 0 : id.sequence;
      e.im_id = id.frame;
      e.obj_id = c;
      e.score = 1.0;
      e.R = Eigen::Matrix3d::Identity();
      e.t_mm = sn.first / static_cast<double>(sn.second) * 1000.0;
      if (icp.iterations > 0) {
        e.R = refined.at(c).R;
        e.t_mm = refined.at(c).t * 1000.0;
      }
      e.time = secs;
      out.push_back(e);
    }
  }
  return out;
}

}  // namespace kg::eval

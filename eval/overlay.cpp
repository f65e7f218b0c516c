// Projects model points of poses onto a colour image, one colour per class.
#include "eval/overlay.h"

#include <cmath>

#include "core/check.h"

namespace kg::eval {

std::array<unsigned char, 3> class_colour(int class_id) {
  // 21 well-separated colours (Kelly's list without white/black), in class-id order.
  static constexpr std::array<std::array<unsigned char, 3>, 21> kPalette = {{
      {255, 179, 0},   {128, 62, 117},  {255, 104, 0},  {166, 189, 215}, {193, 0, 32},   {206, 162, 98},
      {129, 112, 102}, {0, 125, 52},    {246, 118, 142}, {0, 83, 138},   {255, 122, 92}, {83, 55, 122},
      {255, 142, 0},   {179, 40, 81},   {244, 200, 0},  {127, 24, 13},   {147, 170, 0},  {89, 51, 21},
      {241, 58, 19},   {35, 44, 22},    {0, 200, 255}}};
  if (class_id < 1 || class_id > 21) return {128, 128, 128};
  return kPalette[static_cast<size_t>(class_id - 1)];
}

cv::Mat draw_pose_overlay(const cv::Mat& rgb, const Eigen::Matrix3d& K, const std::vector<PosePrediction>& poses,
                          const ModelSet& models) {
  KG_CHECK(rgb.type() == CV_8UC3, "draw_pose_overlay: expected a CV_8UC3 RGB image, got type ", rgb.type());
  cv::Mat out = rgb.clone();
  for (const PosePrediction& p : poses) {
    auto it = models.find(p.class_id);
    if (it == models.end() || it->second.empty()) continue;
    if (!p.pose.R.allFinite() || !p.pose.t.allFinite()) continue;
    const auto colour = class_colour(p.class_id);
    const ModelCloud& m = it->second.points();
    for (Eigen::Index i = 0; i < m.rows(); ++i) {
      const Eigen::Vector3d x = p.pose.R * m.row(i).transpose() + p.pose.t;
      if (x.z() <= 1e-3) continue;
      const Eigen::Vector3d uvw = K * x;
      const long u = std::lround(uvw.x() / uvw.z());
      const long v = std::lround(uvw.y() / uvw.z());
      if (u < 0 || v < 0 || u >= out.cols || v >= out.rows) continue;
      auto& px = out.at<cv::Vec3b>(static_cast<int>(v), static_cast<int>(u));
      px = cv::Vec3b(colour[0], colour[1], colour[2]);
    }
  }
  return out;
}

}  // namespace kg::eval

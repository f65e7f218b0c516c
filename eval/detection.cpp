#include "eval/detection.h"

#include <cstddef>

namespace kg::eval {

Pose pose_of(const nn::kgpose::DetectedPose& d) {
  Pose p;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) p.R(r, c) = d.R[static_cast<size_t>(3 * r + c)];
    p.t(r) = d.t[static_cast<size_t>(r)];
  }
  return p;
}

void set_pose(nn::kgpose::DetectedPose& d, const Pose& p) {
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) d.R[static_cast<size_t>(3 * r + c)] = p.R(r, c);
    d.t[static_cast<size_t>(r)] = p.t(r);
  }
}

}  // namespace kg::eval

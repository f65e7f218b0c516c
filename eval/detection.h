// The network's detections (nn::kgpose::DetectedPose: row-major std::array R, t) in the scoring layout
// (eval::Pose: Eigen R, t) and back. The one conversion every consumer (scoring, ICP, inference) uses.
#pragma once

#include "eval/pose_metrics.h"
#include "nn/kgpose/kgpose_net.h"

namespace kg::eval {

/// The pose of a detection (object -> camera, metres). Not checked: R and t may be non-finite.
Pose pose_of(const nn::kgpose::DetectedPose& d);

/// Writes p into the detection's R and t; class, score and point count are kept.
void set_pose(nn::kgpose::DetectedPose& d, const Pose& p);

}  // namespace kg::eval

// Overlay images: model points of predicted (or ground-truth) poses projected with K onto the colour image.
#pragma once

#include <array>
#include <filesystem>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core/mat.hpp>

#include "eval/scoring.h"

namespace kg::eval {

/// The RGB colour of class id 1..21 (a fixed 21-colour palette; 0 and others: grey).
std::array<unsigned char, 3> class_colour(int class_id);

/// A copy of `rgb` (CV_8UC3, RGB) with the model points of each pose, x_cam = R·m + t, projected with K
/// ((u, v, 1)·w = K·x, so u = fx·x/z + cx without skew) and drawn as 1-pixel dots in the class's colour; points behind the camera
/// (z <= 1 mm) or outside the image are skipped. Poses whose class has no model in `models` are skipped.
/// Throws kg::Error when rgb is not CV_8UC3.
cv::Mat draw_pose_overlay(const cv::Mat& rgb, const Eigen::Matrix3d& K, const std::vector<PosePrediction>& poses,
                          const ModelSet& models);

}  // namespace kg::eval

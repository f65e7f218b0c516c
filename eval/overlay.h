// Overlay images: model points of predicted (or ground-truth) poses projected with K onto the colour image,
// and readable panels (upscaled, 3D boxes, axes, names), prediction beside ground truth, and contact sheets.
#pragma once

#include <array>
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core/mat.hpp>

#include "eval/scoring.h"

namespace kg::eval {

/// The RGB colour of class id 1..21 (a fixed 21-colour palette; 0 and others: grey).
std::array<unsigned char, 3> class_colour(int class_id);

/// A copy of `rgb` (CV_8UC3, RGB) with the model points of each pose, x_cam = R·m + t, projected with K
/// ((u, v, 1)·w = K·x, so u = fx·x/z + cx without skew) and drawn as 1-pixel dots in the class's colour;
/// points behind the camera (z <= 1 mm) or outside the image are skipped. Poses whose class has no model in
/// `models` are skipped. Throws kg::Error when rgb is not CV_8UC3.
cv::Mat draw_pose_overlay(const cv::Mat& rgb, const Eigen::Matrix3d& K,
                          const std::vector<PosePrediction>& poses, const ModelSet& models);

/// The integer factor that brings an image `width` pixels wide to at least min_width (1 when it already is).
int upscale_factor(int width, int min_width);

/// K of an image resized by the integer factor s (cv::resize's pixel-centre convention: u' + 0.5 = s·(u +
/// 0.5)).
Eigen::Matrix3d scale_intrinsics(const Eigen::Matrix3d& K, int s);

/// A panel a person can read: `rgb` (CV_8UC3) upscaled by upscale_factor(cols, min_width), and for each pose
/// whose class has a model its projected 3D bounding box (the model points' extent in the object frame) in
/// the class's colour, its axes (x red, y green, z blue, half the largest extent long) and its class name
/// with the score when score >= 0; `title` in a bar above the image when not empty. Throws kg::Error when rgb
/// is not CV_8UC3 or min_width < 1.
cv::Mat draw_pose_panel(const cv::Mat& rgb, const Eigen::Matrix3d& K,
                        const std::vector<PosePrediction>& poses, const ModelSet& models,
                        const std::string& title, int min_width = 640);

/// The prediction's panel (left) beside the ground truth's (right), each draw_pose_panel with its title, and
/// a legend line under both. Ground-truth poses are drawn without a score.
cv::Mat draw_prediction_and_truth(const cv::Mat& rgb, const Eigen::Matrix3d& K,
                                  const std::vector<PosePrediction>& predicted,
                                  const std::vector<GtObject>& truth, const ModelSet& models,
                                  int min_width = 640);

/// One image of `tiles` (CV_8UC3, any sizes) in a grid of `columns`, each resized to tile_width keeping its
/// aspect ratio, with labels[i] (when given) under tile i. Throws kg::Error when there is no tile, a tile is
/// not CV_8UC3, labels has another length than tiles (and is not empty), or columns / tile_width < 1.
cv::Mat contact_sheet(const std::vector<cv::Mat>& tiles, const std::vector<std::string>& labels, int columns,
                      int tile_width);

}  // namespace kg::eval

// The BOP Challenge's pose errors (bop_toolkit's pose_error.py and misc.py, BOP 2019 onwards): MSSD, MSPD and
// VSD, the symmetry transformations they minimise over, and the average recall over BOP19's thresholds.
// Units: metres and pixels (BOP's files are in millimetres; their readers convert).
#pragma once

#include <vector>

#include <Eigen/Core>
#include <opencv2/core/mat.hpp>

#include "eval/pose_metrics.h"

namespace kg::eval {

/// A symmetry of an object model in its own frame: x -> R x + t (metres).
struct SymmetryTransform {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
};

/// A continuous rotational symmetry (models_info.json's symmetries_continuous): about `axis` through
/// `offset`.
struct ContinuousSymmetry {
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();
};

/// bop_toolkit's get_symmetry_transformations: the identity and each discrete symmetry (4x4, metres), each
/// combined with every rotation of the discretised continuous symmetries, ceil(pi / max_sym_disc_step) steps
/// of 2 pi / that count about the axis (so the point farthest from the axis moves at most max_sym_disc_step
/// of the diameter a step). Throws kg::Error on a zero axis, a non-finite matrix or max_sym_disc_step <= 0.
std::vector<SymmetryTransform> symmetry_transformations(const std::vector<Eigen::Matrix4d>& discrete,
                                                        const std::vector<ContinuousSymmetry>& continuous,
                                                        double max_sym_disc_step = 0.01);

/// Maximum Symmetry-aware Surface Distance: min over the symmetries S of max over the model points x of
/// ‖(R_e x + t_e) − (R_g (R_S x + t_S) + t_g)‖, metres. syms must hold the identity (symmetry_transformations
/// does). Throws kg::Error on no points or no symmetry.
double mssd(const ModelCloud& pts, const Pose& est, const Pose& gt,
            const std::vector<SymmetryTransform>& syms);

/// Maximum Symmetry-aware Projection Distance: the same with the points projected by K, pixels.
double mspd(const ModelCloud& pts, const Pose& est, const Pose& gt, const Eigen::Matrix3d& K,
            const std::vector<SymmetryTransform>& syms);

/// Distance image of a depth image (CV_32F or CV_64F, metres, 0 = no measurement): the distance from the
/// camera centre to each pixel's 3D point (0 stays 0), as bop_toolkit's depth_im_to_dist_im_fast. Returns
/// CV_64F.
cv::Mat depth_to_distance(const cv::Mat& depth, const Eigen::Matrix3d& K);

/// Visible Surface Discrepancy (BOP19: step cost, visibility mode "bop19", distances normalised by the
/// diameter) of one estimate, one error per tau: depth_test is the measured depth, depth_est / depth_gt the
/// model rendered at the estimated / true pose (all the same size, metres, 0 = none); delta (metres) is the
/// visibility tolerance (BOP: 15 mm for YCB-V); taus are fractions of the diameter (metres). An estimate
/// whose visible masks are both empty scores 1. Throws kg::Error when the sizes differ or diameter <= 0.
std::vector<double> vsd(const cv::Mat& depth_test, const cv::Mat& depth_est, const cv::Mat& depth_gt,
                        const Eigen::Matrix3d& K, double delta, const std::vector<double>& taus,
                        double diameter);

/// BOP19's thresholds: 0.05, 0.10, ..., 0.50 (VSD's taus and correctness thresholds, MSSD's as fractions of
/// the diameter) and 5, 10, ..., 50 (MSPD's, pixels at a 640-pixel-wide image; scale by width / 640).
std::vector<double> bop19_fraction_thresholds();
std::vector<double> bop19_mspd_thresholds_px();

/// The recall of each threshold (the share of targets whose error is < the threshold; a target without an
/// estimate has error +inf), averaged over the thresholds: BOP's AR of one error type. errors may be empty
/// (0).
double average_recall(const std::vector<double>& errors, const std::vector<double>& thresholds);
/// VSD's: errors[i][k] is target i's error at tau k; the recall averaged over every (tau, threshold) pair.
double average_recall_vsd(const std::vector<std::vector<double>>& errors,
                          const std::vector<double>& thresholds);

}  // namespace kg::eval

// Yaw about the table normal and circular statistics: diagnostics of whether a model learns which way an
// object faces (a model stuck at one rotation per class shows a predicted yaw spread far below the true one).
// The per-class statistics built from them are in pose_metrics.h (OrientationStats).
#pragma once

#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace kg::eval {

/// The yaw of the true and of the predicted object x axis about the TRUE object z axis, in degrees (−180,
/// 180]. The built-in synthetic objects stand on a table with their z axis along its normal, so this is the
/// turn about the table normal. Both x axes (column 0 of R, camera frame) are projected onto the plane
/// perpendicular to the true z axis (column 2 of R_gt) and measured against one reference direction in that
/// plane: the camera x axis projected onto it, or the camera y axis when the true z axis is within ~6° of the
/// camera x axis. `pred` is NaN when the predicted x axis is (numerically) along the true z axis; both are
/// NaN for non-finite input.
struct YawPair {
  double truth = 0;
  double pred = 0;
};
YawPair yaw_about_true_z(const Eigen::Matrix3d& gt, const Eigen::Matrix3d& pred);

/// |a − b| wrapped onto the circle, degrees in [0, 180].
double angle_distance_deg(double a_deg, double b_deg);

/// Circular standard deviation sqrt(−2 ln R̄) of angles in degrees (R̄ = length of the mean unit vector), in
/// degrees: 0 for identical angles; about sqrt(ln n) radians (≥ 100° for n ≥ 20) for n angles spread evenly
/// over the circle; R̄ is floored at 1e-12, so exactly balanced angles give the cap of 426°. NaN for fewer
/// than 2 angles.
double circular_std_deg(const std::vector<double>& angles_deg);

}  // namespace kg::eval

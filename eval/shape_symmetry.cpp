// The rotation error modulo the bare-shape symmetry of the built-in YCB objects.
#include "eval/shape_symmetry.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Geometry>

#include "eval/pose_metrics.h"

namespace kg::eval {

namespace {

using Eigen::Matrix3d;
using Eigen::Vector3d;

double angle_deg(const Vector3d& a, const Vector3d& b) {
  // atan2 of |a×b| and a·b stays accurate near 0 and 180 degrees, where acos of the dot product does not.
  return std::atan2(a.cross(b).norm(), a.dot(b)) * 180.0 / M_PI;
}

}  // namespace

double rotation_error_modulo_shape_deg(int class_id, const Matrix3d& gt, const Matrix3d& pred) {
  const ShapeSymmetry& s = shape_symmetry(class_id);
  // A continuous axis a: the rotations R·Rot(a, φ) are exactly those mapping a to R·a, and the nearest of
  // them to R̂ is R̂ turned by the angle between R̂·a and R·a.
  auto error = [&](const Matrix3d& S) {
    return s.axis ? angle_deg(pred * *s.axis, gt * S * *s.axis) : rotation_error_deg(gt * S, pred);
  };
  double best = error(Matrix3d::Identity());
  for (const Matrix3d& S : s.turns) best = std::min(best, error(S));
  return best;
}

}  // namespace kg::eval

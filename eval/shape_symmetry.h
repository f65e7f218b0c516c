// The rotation error modulo the bare shapes' symmetries of the 21 YCB classes (data/shape_symmetry.h). A
// diagnostic beside the protocol: it tells "the rotation is wrong" apart from "the rotation is one the shape
// cannot tell from the truth". ADD(S) and its symmetric set are in pose_metrics.h.
#pragma once

#include <Eigen/Core>

#include "data/shape_symmetry.h"

namespace kg::eval {

using data::shape_fixes_yaw;
using data::shape_symmetry;
using data::ShapeSymmetry;

/// Rotation error in degrees, [0, 180], modulo the class's shape symmetry: min over S ∈ {I} ∪ turns of the
/// angle of R̂ᵀ·R·S; with a continuous axis a, min over S of the angle between R̂·a and R·S·a (the minimum
/// over all turns about a, in closed form). Equals rotation_error_deg for a class without symmetry.
double rotation_error_modulo_shape_deg(int class_id, const Eigen::Matrix3d& gt, const Eigen::Matrix3d& pred);

}  // namespace kg::eval

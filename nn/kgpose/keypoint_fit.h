// Pose from keypoints (FFB6D's solver, an option beside the paper's regression): the rigid transform that
// best maps an object's model keypoints onto its voted camera-frame keypoints.
#pragma once

#include <array>
#include <cstdint>

namespace kg::nn::kgpose {

struct RigidFit {
  std::array<double, 9> R{};  // row-major, a proper rotation (det +1)
  std::array<double, 3> t{};  // same units as the inputs
};

/// Least squares without scale (Kabsch / Umeyama): R, t minimising sum_k |R m_k + t - v_k|^2 over the K
/// correspondences. model, votes: K x 3 row-major. A reflection is never returned (the SVD's last sign is
/// corrected). Throws kg::Error when K < 3 or a value is not finite.
RigidFit fit_rigid(const double* model, const double* votes, int64_t K);

}  // namespace kg::nn::kgpose

#include "nn/kgpose/keypoint_fit.h"

#include <cmath>

#include <Eigen/LU>
#include <Eigen/SVD>

#include "core/check.h"

namespace kg::nn::kgpose {

RigidFit fit_rigid(const double* model, const double* votes, int64_t K) {
  KG_CHECK(K >= 3, "fit_rigid: expected at least 3 keypoints, got ", K);
  Eigen::Vector3d mc = Eigen::Vector3d::Zero(), vc = Eigen::Vector3d::Zero();
  for (int64_t k = 0; k < K; ++k) {
    for (int d = 0; d < 3; ++d) {
      KG_CHECK(std::isfinite(model[k * 3 + d]) && std::isfinite(votes[k * 3 + d]), "fit_rigid: keypoint ", k,
               " is not finite");
      mc[d] += model[k * 3 + d];
      vc[d] += votes[k * 3 + d];
    }
  }
  mc /= static_cast<double>(K);
  vc /= static_cast<double>(K);
  // H = sum_k (m_k - mc)(v_k - vc)^T; R = V diag(1, 1, sign) U^T for H = U S V^T.
  Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
  for (int64_t k = 0; k < K; ++k) {
    const Eigen::Vector3d m(model[k * 3] - mc[0], model[k * 3 + 1] - mc[1], model[k * 3 + 2] - mc[2]);
    const Eigen::Vector3d v(votes[k * 3] - vc[0], votes[k * 3 + 1] - vc[1], votes[k * 3 + 2] - vc[2]);
    H += m * v.transpose();
  }
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  D(2, 2) = (svd.matrixV() * svd.matrixU().transpose()).determinant() < 0 ? -1.0 : 1.0;
  const Eigen::Matrix3d R = svd.matrixV() * D * svd.matrixU().transpose();
  const Eigen::Vector3d t = vc - R * mc;
  RigidFit f;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) f.R[static_cast<size_t>(i * 3 + j)] = R(i, j);
    f.t[static_cast<size_t>(i)] = t[i];
  }
  return f;
}

}  // namespace kg::nn::kgpose

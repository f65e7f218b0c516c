// Rotation geometry of KGpose's pose heads: the 6D representation -> R map (paper eq. for R1, R2, R3), and
// the rotation-vector log/exp maps, and the selection of one pose candidate per object.
#pragma once

#include "core/tensor.h"

namespace kg::nn::kgpose {

/// r6: (..., 6) = [r1 | r2] -> R: (..., 3, 3) whose *columns* are R1, R2, R3 (the paper's convention):
///   R1 = N(r1),  R3 = N(R1 × r2),  R2 = R3 × R1,   N(v) = v / |v|.
/// R is orthonormal with det +1 for every input. Degenerate inputs get a defined, NaN-free result:
/// |r1| < eps uses r1 = e_x; |R1 × r2| < eps (r2 zero or parallel to r1) uses R1 × e_k with e_k the axis
/// least aligned with R1. In those cases the gradient to the replaced vector is zero. f32 or f64;
/// differentiable.
Tensor rotation_from_6d(const Tensor& r6, double eps = 1e-8);

/// Rotation vectors (axis * angle, angle in [0, π]) of rotation matrices R: (..., 3, 3) -> (..., 3).
/// Not differentiable (used for selection only). Robust near 0 and near π.
Tensor rotation_log(const Tensor& R);
/// Rotation matrices of rotation vectors w: (..., 3) -> (..., 3, 3) (Rodrigues). Not differentiable.
Tensor rotation_exp(const Tensor& w);

/// Indices of the chosen candidates of one object (paper §"Selecting", argmin ||R_i − R̄||): the rotation
/// candidate nearest in Frobenius norm to the chordal mean R̄ (the element-wise mean of the candidate
/// matrices), and the translation nearest to the mean translation. Ties go to the lowest index.
struct CandidateSelection {
  int64_t rotation_index = -1;
  int64_t translation_index = -1;
};
/// R: (P, 3, 3), t: (P, 3), P >= 1 candidates. Throws kg::Error on P == 0 or bad shapes.
CandidateSelection select_candidates(const Tensor& R, const Tensor& t);

}  // namespace kg::nn::kgpose

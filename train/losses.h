// The KGpose training losses (paper eq. 2-3 and design.md), as compositions of differentiable ops (autograd
// does the backward). All take f32 or f64 tensors of one dtype and return 0-d tensors of that dtype.
//
// Conventions (FFB6D's, facts.md §3.5): labels are i64 class ids per point, 0 = background; "foreground" is
// label > 0. The per-point regression losses are normalised per sample by its foreground count + 1e-3 and
// summed over the batch (and, for keypoints, over the keypoints), as FFB6D's of_l1_loss(...).sum().
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "core/tensor.h"

namespace kg::model {
struct TrainConfig;
}

namespace kg::train {

/// Focal loss (Lin et al.) with no alpha, averaged over all B*N points:
///   mean_n  -(1 - p_n)^gamma * log p_n,  p_n = softmax(logits)[label_n] at point n.
/// logits: (B, C, N), labels: (B, N) i64 in [0, C). detach_weight = true stops the gradient through the
/// (1 - p)^gamma factor, as FFB6D's implementation does (`Variable(logpt.data.exp())`); the default
/// differentiates the whole expression. class_balance = q > 0 weights point n by c(label_n)^-q, c the count
/// of that class over the B*N points, the weights scaled to mean 1 (q = 1: each class present in the batch
/// weighs alike, whatever its size). Throws kg::Error on bad shapes/dtypes or a label outside [0, C).
Tensor focal_loss(const Tensor& logits, const Tensor& labels, double gamma = 2.0, bool detach_weight = false,
                  double class_balance = 0.0);

/// L1 keypoint-offset loss: sum_b sum_k sum_{n fg} |pred - target|_1 / (n_fg(b) + 1e-3).
/// pred, target: (B, K, N, 3) offsets (point - keypoint; permute the data's (B, N, K, 3) targets with
/// permute({0, 2, 1, 3})); labels: (B, N). Throws on shape/dtype mismatches.
Tensor keypoint_offset_loss(const Tensor& pred, const Tensor& target, const Tensor& labels);

/// Keypoint geometry loss: for every foreground point, sum over keypoint pairs i < j of
/// 1 - cos(kp^pred_i - kp^pred_j, kp^true_i - kp^true_j), normalised and summed as keypoint_offset_loss.
/// Since kp = point - offset, kp_i - kp_j = offset_j - offset_i, so it is computed from the offsets. cos uses
/// torch's cosine_similarity rule a.b / (max(|a|, 1e-8) max(|b|, 1e-8)). Same shapes as keypoint_offset_loss.
Tensor keypoint_geometry_loss(const Tensor& pred, const Tensor& target, const Tensor& labels);

/// L1 translation loss over points: sum_b sum_{n fg} |t_pred - t_true|_1 / (n_fg(b) + 1e-3).
/// pred, target: (B, N, 3) (the per-point candidate translation and its object's true translation), labels
/// (B, N).
Tensor translation_loss(const Tensor& pred, const Tensor& target, const Tensor& labels);

/// ADD of a rotation: mean_p |R_pred m_p - R_gt m_p|; R_pred, R_gt: (O, 3, 3), points: (O, P, 3) -> (O).
Tensor add_rotation_distance(const Tensor& R_pred, const Tensor& R_gt, const Tensor& points);
/// ADD-S: mean_p min_q |R_gt m_p - R_pred m_q| (for each ground-truth point its nearest predicted point,
/// the evaluation's direction). Same shapes -> (O). Memory O * P^2 * 3 elements (P = a few hundred).
Tensor adds_rotation_distance(const Tensor& R_pred, const Tensor& R_gt, const Tensor& points);
/// Rotation loss over O objects: mean over objects of ADD-S where symmetric[o], else ADD. O = 0 gives 0.
/// Throws when symmetric.size() != O or the shapes are wrong.
Tensor rotation_loss(const Tensor& R_pred, const Tensor& R_gt, const Tensor& points,
                     const std::vector<bool>& symmetric);
/// symmetric[o] = cls_ids[o] is in symmetric_ids; cls_ids: (O) i64.
std::vector<bool> symmetric_flags(const Tensor& cls_ids, const std::vector<int64_t>& symmetric_ids);

struct LossWeights {
  double alpha = 2.0, beta = 1.0, gamma = 1.0, mu = 2.0, delta = 0.01;
  double focal_gamma = 2.0;
  bool focal_detach_weight = false;
  double seg_class_balance = 0.0;
};
/// The weights of train config `t` at a 0-based epoch (delta from loss_delta()).
LossWeights loss_weights(const model::TrainConfig& t, int64_t epoch);

struct LossInputs {
  Tensor seg_logits;                          // (B, C, N)
  Tensor labels;                              // (B, N) i64
  Tensor kp_offsets_pred, kp_offsets_target;  // (B, K, N, 3)
  Tensor t_pred, t_target;                    // (B, N, 3)
  Tensor R_pred, R_gt;                        // (O, 3, 3): the selected rotation of each object instance
  Tensor model_points;                        // (O, P, 3)
  std::vector<bool> symmetric;                // (O)
};

/// Each term and total = alpha seg + beta kp + gamma geom + delta (rot + mu t).
struct LossTerms {
  Tensor seg, kp, geom, t, rot, total;
  /// {"seg", "kp", "geom", "t", "rot", "total"} -> value.
  std::map<std::string, double> values() const;
  /// Name of the first term (in the order above) that is NaN or infinite, or "" when all are finite.
  std::string first_non_finite() const;
};
LossTerms compute_losses(const LossInputs& in, const LossWeights& w);

}  // namespace kg::train

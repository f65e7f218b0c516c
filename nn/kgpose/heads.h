// KGpose's per-point prediction heads (design.md): a shared MLP (PointHead) used for the segmentation,
// keypoint-offset, rotation and translation heads; the helpers that turn its raw (B, out, N) output into
// keypoint offsets, rotations and translations; and the per-object candidate selection of the final pose.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "core/random.h"
#include "nn/conv.h"
#include "nn/sequential.h"

namespace kg::nn::kgpose {

/// A shared MLP over per-point features: for each hidden width h, 1x1 Conv1d (no bias, BN follows) ->
/// BatchNorm1d -> Mish; then a plain 1x1 Conv1d (with bias, no BN/activation) to `out` channels.
/// Parameter names (PyTorch style): hidden block i is "layers.<i>.conv.weight", "layers.<i>.bn.{weight,bias,
/// running_mean,running_var,num_batches_tracked}"; the final conv is "layers.<H>.weight", "layers.<H>.bias"
/// with H = hidden.size().
/// Uses: segmentation (out = 22 classes), keypoint offsets (out = 8*3, see keypoint_offsets_from_head),
/// rotation (out = 6, see rotations_from_head), translation residual (out = 3, see
/// translation_from_residual).
class PointHead : public UnaryModule {
 public:
  struct Options {
    int64_t in = 1;
    std::vector<int64_t> hidden = {128, 128};  // may be empty (a single linear conv)
    int64_t out = 1;
    double bn_momentum = 0.1;  // PyTorch convention
  };
  /// Throws kg::Error unless in, out and every hidden width are >= 1.
  PointHead(const Options& opt, Generator& gen);
  /// x: (B, in, N) -> (B, out, N). Throws kg::Error (naming the shape) when x is not (B, in, N).
  Tensor forward(const Tensor& x) const override;
  const Options& options() const { return opt_; }
  std::shared_ptr<Sequential> layers;

 private:
  Options opt_;
};

/// Keypoint-offset head output (B, K*3, N), channel k*3 + d = coordinate d of keypoint k's offset
/// -> (B, N, K, 3). Differentiable. Throws kg::Error unless head is 3-D with K*3 channels.
Tensor keypoint_offsets_from_head(const Tensor& head, int64_t num_keypoints = 8);

/// Rotation head output (B, 6, N) = [r1 | r2] per point -> R (B, N, 3, 3) by rotation_from_6d (columns
/// R1, R2, R3). Differentiable. Throws kg::Error unless head is (B, 6, N).
Tensor rotations_from_head(const Tensor& head);

/// Translation per point (design.md): t = voted keypoint centre + Δt.
/// kp_center: (B, N, 3) camera-frame centre of the point's voted keypoints (m), delta: (B, 3, N) the
/// translation head's output (m) -> t (B, N, 3). Differentiable in both. Throws kg::Error on other shapes.
Tensor translation_from_residual(const Tensor& kp_center, const Tensor& delta);

/// The pose chosen for one object.
struct ObjectPose {
  Tensor R;  // (3, 3): R[b, rotation_index], differentiable (gradient reaches that candidate only)
  Tensor t;  // (3): t[b, translation_index], likewise
  int64_t rotation_index = -1;     // point index in [0, N) of the chosen rotation candidate
  int64_t translation_index = -1;  // point index in [0, N) of the chosen translation candidate
  int64_t num_candidates = 0;      // number of points of sample b with label c
};

/// Paper §"Selecting": the candidates of object c in sample b are the points of b with labels == c (ground
/// truth in training, predicted at inference); select_candidates picks the rotation nearest to the chordal
/// mean (Frobenius norm) and the translation nearest to the mean translation (not differentiable). R/t of the
/// chosen points are returned as views of R/t, so gradients flow into the chosen candidates only. R: (B, N,
/// 3, 3), t: (B, N, 3) f32/f64, labels: (B, N) i64. Throws kg::Error on bad shapes/dtypes, b outside [0, B),
/// or when sample b has no point with label c (the message names b and c).
ObjectPose select_object_pose(const Tensor& R, const Tensor& t, const Tensor& labels, int64_t b, int64_t c);

}  // namespace kg::nn::kgpose

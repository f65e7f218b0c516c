// Object-level pose branch (an option beside the paper's pose branch; docs/decisions.md "Object-level pose
// encoder"): a PointNet over each segment's own points in segment-centred coordinates, max-pooled per
// segment, and a head that sees only that pooled feature and the class. It gives the rotation and,
// optionally, the translation as the segment's mean point plus a regressed offset. Every point of a segment
// gets the same candidate, so the per-object selection is exact and the loss of the selected candidate trains
// the whole segment's encoder through its max-pool.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "core/random.h"
#include "nn/conv.h"
#include "nn/module.h"
#include "nn/sequential.h"

namespace kg::nn::kgpose {

/// Columns the encoder reads per point (KGposeInputs::points): xyz, rgb, normal. Its input channels are xyz
/// minus the segment's mean xyz, times 10 (decimetres: unit-scale for objects of 5-30 cm), rgb - 0.5 and,
/// with Options::normals, the normal.
constexpr int64_t kObjectEncoderInputs = 9;

class ObjectPoseEncoder : public Module {
 public:
  struct Options {
    std::vector<int64_t> widths = {64, 128, 256};  // shared point MLP (1x1 conv with bias -> Mish each)
    std::vector<int64_t> hidden = {128, 128};      // rotation MLP on [pooled feature, one-hot class]
    int64_t num_classes = 22;
    bool translation = false;  // also regress t = segment mean + offset (head outputs 6 + 3)
    /// Training only: each segment's centred points and normals are turned by a random angle about the
    /// camera ray through the segment's mean point, and the output turned back. A turn about that ray keeps
    /// what the camera sees (the same surface, turned in the image), so it is an exact augmentation of the
    /// geometry that makes every object seen at new in-plane angles. The angle is a hash of the segment's
    /// mean point, so it needs no RNG state (the points are resampled each epoch, and with them the angle).
    bool inplane_augment = false;
    /// > 0, at inference (eval mode) only: a segment's points farther than this many times the median
    /// distance from its coordinate-wise median point are left out of its encoding and its mean (points of
    /// other objects or the table that the predicted segmentation labelled as this class); they still get the
    /// segment's candidate. Training segments are the true ones. 0: all points.
    double outlier_factor = 0;
    /// The normals as input channels. Off, the encoder learnt faster on the synthetic frames (their normals,
    /// from noisy 160x120 depth, are mostly noise at an object's scale; docs/benchmarks.md).
    bool normals = true;
  };
  struct Output {
    Tensor R;  // (B, N, 3, 3): the rotation candidate of every point (one per segment)
    Tensor t;  // (B, N, 3) m: the segment's mean point + the regressed offset; undefined unless translation
  };
  /// No BatchNorm anywhere: statistics over all N points would be dominated by the background, and per-object
  /// normalisation would remove the scale the rotation is read from. Throws kg::Error on a width < 1, empty
  /// widths or num_classes < 2.
  ObjectPoseEncoder(const Options& opt, Generator& gen);

  /// points: (B, N, >= 9) f32 (xyz m, rgb/255, normal, as KGposeInputs::points), labels: (B, N) i64 in
  /// [0, num_classes) (0 = background, whose points get a rotation too but form no segment)
  /// -> Output. Throws kg::Error on bad shapes.
  Output forward(const Tensor& points, const Tensor& labels) const;

  const Options& options() const { return opt_; }
  std::shared_ptr<Sequential> point_mlp;  // "point_mlp."
  std::shared_ptr<Sequential> head;       // "head."

 private:
  Options opt_;
};

}  // namespace kg::nn::kgpose

// Per-segment average and max pooling of per-point features, broadcast back onto the points of each segment
// (design.md "Aggregation": the pooled features of an object's segment are concatenated onto every point of
// that segment before the rotation and translation heads).
#pragma once

#include <cstdint>

#include "core/tensor.h"

namespace kg::nn::kgpose {

/// feats: (B, D, N) f32/f64 (any strides), labels: (B, N) i64 with values in [0, num_classes) -> (B, 3D, N) =
/// [feats ; mean over the point's segment ; max over the point's segment] along the channels. A segment is
/// the set of points of one sample with one label. When !include_background, label 0 is no segment: its
/// points get zeros in the pooled channels (their own features are kept).
/// Differentiable in feats: the mean's gradient goes to every member of the segment, the max's to the
/// arg-max point (first occurrence) of each channel. Labels are constants.
/// Throws kg::Error on bad shapes or dtypes, num_classes < 1, or a label outside [0, num_classes) (naming
/// it).
Tensor segment_pool(const Tensor& feats, const Tensor& labels, int64_t num_classes,
                    bool include_background = true);

}  // namespace kg::nn::kgpose

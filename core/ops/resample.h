// Spatial resampling of (B, C, H, W) tensors to a given output size, matching
// torch.nn.functional.interpolate. f32 and f64; any strides (made contiguous). Work is split over the B*C
// planes.
#pragma once

#include <cstdint>

#include "core/tensor.h"

namespace kg {

/// interpolate(mode='bilinear'). x: (B, C, H, W) -> (B, C, out_h, out_w). Source coordinate of output i:
/// align_corners: i * (in - 1) / (out - 1) (0 when out == 1); otherwise (i + 0.5) * in / out - 0.5, clamped
/// at 0 below; the upper neighbour is clamped to in - 1. Weights computed in x's dtype as torch does.
/// Backward scatters the gradient with the same weights; saves nothing but shapes.
/// Throws kg::Error unless x is 4-D with H, W >= 1 and out sizes >= 1.
Tensor upsample_bilinear2d(const Tensor& x, int64_t out_h, int64_t out_w, bool align_corners);

/// interpolate(mode='nearest') (torch's legacy rule): src = min(floor(dst * (float)in / out), in - 1),
/// with the scale in single precision as torch computes it. Shapes and throws as upsample_bilinear2d.
/// Backward sums the output gradients into their source pixels.
Tensor upsample_nearest2d(const Tensor& x, int64_t out_h, int64_t out_w);

}  // namespace kg

// 2-D pooling over the last two dims of (B, C, H, W) or (C, H, W) tensors, with torch's output-size rules.
// f32 and f64; any strides (made contiguous). Work is split over the B*C planes.
#pragma once

#include <cstdint>

#include "core/tensor.h"

namespace kg {

struct Pool2dOptions {
  int64_t kernel_h = 2, kernel_w = 2;
  int64_t stride_h = 0, stride_w = 0;  // 0 = the kernel size (torch's default)
  int64_t pad_h = 0, pad_w = 0;        // at most half the kernel size
  bool ceil_mode = false;         // ceil instead of floor for the output size (last window starts inside)
  bool count_include_pad = true;  // avg_pool2d only: divide by the window size including padding
};
/// Square kernel; stride 0 means the kernel size.
Pool2dOptions pool2d(int64_t kernel, int64_t stride = 0, int64_t padding = 0, bool ceil_mode = false);

/// Max over each window; padding counts as -inf. x: (B, C, H, W) or (C, H, W) -> (B, C, OH, OW) with
/// OH = floor_or_ceil((H + 2 pad - kernel) / stride) + 1. NaN propagates (a NaN wins the window).
/// Backward saves the argmax index of every output (flat h * W + w in its plane, the first max on ties) and
/// sends each output gradient there. Throws kg::Error on a bad rank, sizes < 1, pad > kernel / 2 or an
/// empty output.
Tensor max_pool2d(const Tensor& x, const Pool2dOptions& opt);
/// max_pool2d that also returns the i64 argmax indices (same shape as the values).
struct PoolWithIndices {
  Tensor values, indices;
};
PoolWithIndices max_pool2d_with_indices(const Tensor& x, const Pool2dOptions& opt);

/// Mean over each window. With count_include_pad (torch's default) the divisor counts padded positions
/// inside the padded input; otherwise only real ones. Shapes and throws as max_pool2d. Saves nothing.
Tensor avg_pool2d(const Tensor& x, const Pool2dOptions& opt);

/// Mean over torch's adaptive bins: output (oh, ow), bin i spans [floor(i * H / oh), ceil((i + 1) * H / oh))
/// (bins may overlap when H is not a multiple of oh). x: (B, C, H, W) or (C, H, W) -> (B, C, oh, ow).
/// Saves nothing. Throws kg::Error on a bad rank or output sizes < 1.
Tensor adaptive_avg_pool2d(const Tensor& x, int64_t out_h, int64_t out_w);

}  // namespace kg

// Convolutions: conv2d (NCHW, groups = 1, stride / padding / dilation, bias) and the 1x1 (pointwise) conv1d
// of point features. f32 runs the GEMM-based kernels of core/kernels/conv.h (threaded inside; the bias is
// folded into the forward GEMM), f64 the reference loops of core/kernels/ref/conv.h (for gradcheck).
#pragma once

#include <cstdint>

#include "core/kernels/conv.h"
#include "core/tensor.h"

namespace kg {

struct Conv2dOptions {
  int64_t stride_h = 1, stride_w = 1;
  int64_t pad_h = 0, pad_w = 0;
  int64_t dil_h = 1, dil_w = 1;
};
/// Square stride / padding / dilation.
Conv2dOptions conv2d_opts(int64_t stride = 1, int64_t padding = 0, int64_t dilation = 1);

/// torch.nn.functional.conv2d with groups = 1. x: (B, C, H, W), w: (O, C, KH, KW), bias: (O) or undefined ->
/// (B, O, OH, OW), OH = (H + 2 pad - dil (KH - 1) - 1) / stride + 1. All of one dtype (f32 or f64).
/// Backward saves x (when w needs a gradient) and w (when x does).
/// Throws kg::Error on wrong ranks, channel mismatch, bad stride/padding/dilation or an empty output.
Tensor conv2d(const Tensor& x, const Tensor& w, const Tensor& bias, const Conv2dOptions& opt);

/// The kernel-level shape of conv2d(x, w, ..., opt): x (B, C, H, W), w (O, C, KH, KW). No checks (conv2d
/// checks).
Conv2dShape conv2d_shape(const Tensor& x, const Tensor& w, const Conv2dOptions& opt);
inline Tensor conv2d(const Tensor& x, const Tensor& w, const Tensor& bias = Tensor(), int64_t stride = 1,
                     int64_t padding = 0, int64_t dilation = 1) {
  return conv2d(x, w, bias, conv2d_opts(stride, padding, dilation));
}

/// Pointwise conv over point features (torch Conv1d with kernel size 1): y_b = w * x_b + bias.
/// x: (B, C, N) (any strides: a (B, N, C) tensor transposed costs no copy), w: (O, C, 1) or (O, C),
/// bias: (O) or undefined -> (B, O, N). One GEMM per batch. Backward saves x and w.
/// Throws kg::Error on wrong ranks, channel mismatch or dtype mismatch.
Tensor conv1d_1x1(const Tensor& x, const Tensor& w, const Tensor& bias = Tensor());

}  // namespace kg

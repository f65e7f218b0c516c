// 2-D convolution kernels on raw pointers (NCHW, groups = 1), built on the blocked SGEMM driver.
//
// Shapes: x (B, C, H, W), w (O, C, KH, KW), bias (O) or null, y (B, O, OH, OW).
// Algorithm (docs/kernels.md): forward with stride 1 and rows about a tile wide is a direct convolution (an
// indirect micro-kernel reads the zero-padded image in place, B is never packed); otherwise an implicit GEMM
// per image, y_b(O, OH*OW) = w(O, C*KH*KW) * col_b, with the GEMM's B panels packed straight from x. Backward
// input is, for stride 1, the forward convolution of gy with the flipped, transposed weight; for stride > 1 a
// chunked col = w^T * gy followed by col2im. Backward weight is one GEMM per image, gw += gy_b * colT_b,
// whose B panels are gathered (AVX-512: loaded along pixels and transposed in registers) from the padded
// image. Large 3x3 stride-1 layers take Winograd F(2x2, 3x3) instead, in all three passes (winograd.h;
// AVX-512). All entries are threaded internally (parallel_for) and use cached per-thread workspaces (no fresh
// pages per call).
#pragma once

#include <cstdint>

#include "core/kernels/kernels.h"

namespace kg {

struct Conv2dShape {
  int64_t B = 1, C = 1, H = 1, W = 1;  // input
  int64_t O = 1, KH = 1, KW = 1;       // output channels, kernel size
  int64_t stride_h = 1, stride_w = 1, pad_h = 0, pad_w = 0, dil_h = 1, dil_w = 1;
  int64_t OH() const { return (H + 2 * pad_h - dil_h * (KH - 1) - 1) / stride_h + 1; }
  int64_t OW() const { return (W + 2 * pad_w - dil_w * (KW - 1) - 1) / stride_w + 1; }
  /// Multiply-adds * 2 of one forward pass.
  double flops() const { return 2.0 * B * O * OH() * OW() * C * KH * KW; }
};

/// Throws kg::Error unless every size is >= 1 (pads >= 0) and the output is non-empty.
void conv2d_check_shape(const Conv2dShape& s);

/// y = conv(x, w) + bias (bias may be null). y: (B, O, OH, OW), overwritten.
void conv2d_forward(float* y, const float* x, const float* w, const float* bias, const Conv2dShape& s);
/// gx = d loss / d x given gy (B, O, OH, OW). gx: (B, C, H, W), overwritten.
void conv2d_backward_input(float* gx, const float* gy, const float* w, const Conv2dShape& s);
/// gw = d loss / d w (O, C, KH, KW) and, when gbias is not null, gbias = sum of gy over B, OH, OW (O).
/// Both are overwritten (not accumulated): the autograd engine accumulates into leaves.
void conv2d_backward_weight(float* gw, float* gbias, const float* gy, const float* x, const Conv2dShape& s);

/// The same three entries on an explicit ISA (tests, benchmarks); throws kg::Error if it is unsupported.
void conv2d_forward(float* y, const float* x, const float* w, const float* bias, const Conv2dShape& s,
                    Isa isa);
void conv2d_backward_input(float* gx, const float* gy, const float* w, const Conv2dShape& s, Isa isa);
void conv2d_backward_weight(float* gw, float* gbias, const float* gy, const float* x, const Conv2dShape& s,
                            Isa isa);

}  // namespace kg

// Winograd F(2x2, 3x3) convolution for 3x3, stride-1, undilated convolutions (internal to core/kernels; the
// algorithm is in docs/kernels.md). Y = A^T [(G g G^T) . (B^T d B)] A per 2 x 2 output tile: 16 multiplies
// per tile and channel pair instead of 36, as 16 GEMMs M_xi (O x tiles) = U_xi (O x C) * V_xi (C x tiles) on
// the ISA's micro-kernel, between an input and an output transform (kernel_abi.h, AVX-512 only).
#pragma once

#include <cstdint>

#include "core/kernels/conv.h"
#include "core/kernels/kernel_abi.h"

namespace kg::kernels_detail {

/// Whether conv2d of s on uk takes Winograd: 3x3, stride 1, dilation 1, padding <= 2, at least 32 input and
/// output channels, 96 tiles over the batch and 2^20 tiles x C x O, the ISA's transforms present, and not
/// switched off (KernelTuning::conv_winograd, tuning.h).
bool winograd_applies(const Conv2dShape& s, const GemmUkernel& uk);

/// y = conv(x, w) + bias over s (winograd_applies(s, uk) must hold). When `flipped`, the weights are those of
/// conv backward input: g(o, c) = w[c][o] rotated by 180 degrees, w of shape (s.C, s.O, 3, 3).
void conv2d_winograd(float* y, const float* x, const float* w, bool flipped, const float* bias,
                     const Conv2dShape& s, const GemmUkernel& uk);

/// Whether conv2d backward weight of s takes Winograd: winograd_applies, at least 128 channels each way and
/// 256 tiles.
bool winograd_backward_weight_applies(const Conv2dShape& s, const GemmUkernel& uk);

/// gw = d loss / d w (O, C, 3, 3) of the convolution s (winograd_backward_weight_applies must hold),
/// overwritten: gw(o, c) = G^T [sum over tiles of (A Y A^T) . (B^T d B)] G, as 16 GEMMs over the tiles.
void conv2d_winograd_backward_weight(float* gw, const float* gy, const float* x, const Conv2dShape& s,
                                     const GemmUkernel& uk);

}  // namespace kg::kernels_detail

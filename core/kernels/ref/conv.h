// Reference direct convolution (templates over float/double): the specification of core/kernels/conv.h and
// the f64 path of the conv op (gradcheck). Plain loops, single-threaded, slow: for tests and small shapes
// only.
#pragma once

#include <cstdint>

#include "core/kernels/conv.h"

namespace kg::ref {

/// y (B, O, OH, OW) = conv(x (B, C, H, W), w (O, C, KH, KW)) + bias (O, or null). Overwrites y.
template <class T>
void conv2d_forward_ref(T* y, const T* x, const T* w, const T* bias, const Conv2dShape& s) {
  const int64_t OH = s.OH(), OW = s.OW();
  for (int64_t b = 0; b < s.B; ++b)
    for (int64_t o = 0; o < s.O; ++o)
      for (int64_t oh = 0; oh < OH; ++oh)
        for (int64_t ow = 0; ow < OW; ++ow) {
          T acc = bias ? bias[o] : T(0);
          for (int64_t c = 0; c < s.C; ++c)
            for (int64_t kh = 0; kh < s.KH; ++kh) {
              const int64_t ih = oh * s.stride_h - s.pad_h + kh * s.dil_h;
              if (ih < 0 || ih >= s.H) continue;
              for (int64_t kw = 0; kw < s.KW; ++kw) {
                const int64_t iw = ow * s.stride_w - s.pad_w + kw * s.dil_w;
                if (iw < 0 || iw >= s.W) continue;
                acc += x[((b * s.C + c) * s.H + ih) * s.W + iw] * w[((o * s.C + c) * s.KH + kh) * s.KW + kw];
              }
            }
          y[((b * s.O + o) * OH + oh) * OW + ow] = acc;
        }
}

/// gx (B, C, H, W) from gy (B, O, OH, OW). Overwrites gx.
template <class T>
void conv2d_backward_input_ref(T* gx, const T* gy, const T* w, const Conv2dShape& s) {
  const int64_t OH = s.OH(), OW = s.OW();
  for (int64_t i = 0; i < s.B * s.C * s.H * s.W; ++i) gx[i] = T(0);
  for (int64_t b = 0; b < s.B; ++b)
    for (int64_t o = 0; o < s.O; ++o)
      for (int64_t oh = 0; oh < OH; ++oh)
        for (int64_t ow = 0; ow < OW; ++ow) {
          const T g = gy[((b * s.O + o) * OH + oh) * OW + ow];
          for (int64_t c = 0; c < s.C; ++c)
            for (int64_t kh = 0; kh < s.KH; ++kh) {
              const int64_t ih = oh * s.stride_h - s.pad_h + kh * s.dil_h;
              if (ih < 0 || ih >= s.H) continue;
              for (int64_t kw = 0; kw < s.KW; ++kw) {
                const int64_t iw = ow * s.stride_w - s.pad_w + kw * s.dil_w;
                if (iw < 0 || iw >= s.W) continue;
                gx[((b * s.C + c) * s.H + ih) * s.W + iw] += g * w[((o * s.C + c) * s.KH + kh) * s.KW + kw];
              }
            }
        }
}

/// gw (O, C, KH, KW) and gbias (O, or null) from gy and x. Overwrites both.
template <class T>
void conv2d_backward_weight_ref(T* gw, T* gbias, const T* gy, const T* x, const Conv2dShape& s) {
  const int64_t OH = s.OH(), OW = s.OW();
  for (int64_t o = 0; o < s.O; ++o) {
    if (gbias) {
      T acc = 0;
      for (int64_t b = 0; b < s.B; ++b)
        for (int64_t p = 0; p < OH * OW; ++p) acc += gy[(b * s.O + o) * OH * OW + p];
      gbias[o] = acc;
    }
    for (int64_t c = 0; c < s.C; ++c)
      for (int64_t kh = 0; kh < s.KH; ++kh)
        for (int64_t kw = 0; kw < s.KW; ++kw) {
          T acc = 0;
          for (int64_t b = 0; b < s.B; ++b)
            for (int64_t oh = 0; oh < OH; ++oh) {
              const int64_t ih = oh * s.stride_h - s.pad_h + kh * s.dil_h;
              if (ih < 0 || ih >= s.H) continue;
              for (int64_t ow = 0; ow < OW; ++ow) {
                const int64_t iw = ow * s.stride_w - s.pad_w + kw * s.dil_w;
                if (iw < 0 || iw >= s.W) continue;
                acc += gy[((b * s.O + o) * OH + oh) * OW + ow] * x[((b * s.C + c) * s.H + ih) * s.W + iw];
              }
            }
          gw[((o * s.C + c) * s.KH + kh) * s.KW + kw] = acc;
        }
  }
}

}  // namespace kg::ref

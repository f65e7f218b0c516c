// Bilinear and nearest upsampling (any output size, so downsampling too) with torch's index rules.
// Per-axis source indices and weights are precomputed once; planes run in parallel.
#include "core/ops/resample.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "core/autograd/node.h"
#include "core/kernels/kernels.h"
#include "core/ops.h"
#include "core/ops/dispatch.h"
#include "core/parallel.h"

namespace kg {
namespace {

struct Dims {
  int64_t P = 1, H = 1, W = 1, OH = 1, OW = 1;
};

Dims resample_dims(const Tensor& x, int64_t out_h, int64_t out_w, const char* op) {
  KG_CHECK(x.dim() == 4, op, ": expected x (B, C, H, W), got ", shape_str(x.shape()));
  KG_CHECK(x.size(2) >= 1 && x.size(3) >= 1, op, ": empty spatial size in x ", shape_str(x.shape()));
  KG_CHECK(out_h >= 1 && out_w >= 1, op, ": output size (", out_h, ", ", out_w, ") must be >= 1");
  return {x.size(0) * x.size(1), x.size(2), x.size(3), out_h, out_w};
}

int64_t plane_grain(int64_t elems) { return std::max<int64_t>(1, 16384 / std::max<int64_t>(elems, 1)); }

/// One axis of bilinear interpolation: output i reads i0[i] and i1[i] with weights l0[i], l1[i].
template <class T>
struct LinearAxis {
  std::vector<int64_t> i0, i1;
  std::vector<T> l0, l1;
  LinearAxis(int64_t in, int64_t out, bool align_corners) : i0(out), i1(out), l0(out), l1(out) {
    const T scale = align_corners ? (out > 1 ? static_cast<T>(in - 1) / static_cast<T>(out - 1) : T(0))
                                  : static_cast<T>(in) / static_cast<T>(out);
    for (int64_t i = 0; i < out; ++i) {
      T src = align_corners ? scale * static_cast<T>(i)
                            : scale * (static_cast<T>(i) + static_cast<T>(0.5)) - static_cast<T>(0.5);
      if (src < T(0)) src = T(0);
      const int64_t a = std::min(static_cast<int64_t>(src), in - 1);
      const T lam = std::min(std::max(src - static_cast<T>(a), T(0)), T(1));
      i0[i] = a;
      i1[i] = a + (a < in - 1 ? 1 : 0);
      l1[i] = lam;
      l0[i] = T(1) - lam;
    }
  }
};

/// out = wa * a + wb * b over n values (float: kernel table).
template <class T>
void blend_rows(T* out, const T* a, T wa, const T* b, T wb, int64_t n) {
  if constexpr (std::is_same_v<T, float>) {
    const KernelTable& k = kernels();
    k.mul_scalar(out, a, wa, n);
    k.axpy(out, b, wb, n);
  } else {
    for (int64_t i = 0; i < n; ++i) out[i] = wa * a[i] + wb * b[i];
  }
}
/// y += s * a over n values (y does not alias a).
template <class T>
void axpy_row(T* y, const T* a, T s, int64_t n) {
  if constexpr (std::is_same_v<T, float>) {
    kernels().axpy(y, a, s, n);
  } else {
    for (int64_t i = 0; i < n; ++i) y[i] += s * a[i];
  }
}

/// Input rows that some output row reads (downsampling skips the others).
template <class T>
std::vector<char> rows_used(const LinearAxis<T>& ah, int64_t H) {
  std::vector<char> used(static_cast<size_t>(H), 0);
  for (size_t i = 0; i < ah.i0.size(); ++i) {
    used[static_cast<size_t>(ah.i0[i])] = 1;
    used[static_cast<size_t>(ah.i1[i])] = 1;
  }
  return used;
}

// Bilinear interpolation is separable: both passes below first interpolate along W for the input rows that
// are used (H x OW values per plane, in a per-thread buffer), then blend pairs of those rows along H with
// vector kernels. Same arithmetic as torch's h0 (w0 a + w1 b) + h1 (w0 c + w1 d), with about half the
// gathers.

struct BilinearBackward final : autograd::Node {
  Dims d;
  bool align_corners = false;
  Shape in_shape;
  std::vector<Tensor> apply(const Tensor& g_in) override {
    const Tensor gy = g_in.contiguous();
    Tensor gx = zeros(in_shape, gy.dtype());
    detail::visit_float(gy.dtype(), "upsample_bilinear2d backward", [&]<class T>() {
      const LinearAxis<T> ah(d.H, d.OH, align_corners), aw(d.W, d.OW, align_corners);
      const T* pg = gy.data<T>();
      T* px = gx.data<T>();
      const std::vector<char> used = rows_used(ah, d.H);
      parallel_for(0, d.P, plane_grain(d.OH * d.OW), [&](int64_t b, int64_t e) {
        std::vector<T> tmp(static_cast<size_t>(d.H * d.OW));
        for (int64_t p = b; p < e; ++p) {
          T* out = px + p * d.H * d.W;
          const T* g = pg + p * d.OH * d.OW;
          std::fill(tmp.begin(), tmp.end(), T(0));
          for (int64_t oh = 0; oh < d.OH; ++oh) {  // transpose of the H blend
            axpy_row(tmp.data() + ah.i0[oh] * d.OW, g + oh * d.OW, ah.l0[oh], d.OW);
            axpy_row(tmp.data() + ah.i1[oh] * d.OW, g + oh * d.OW, ah.l1[oh], d.OW);
          }
          for (int64_t h = 0; h < d.H; ++h) {  // transpose of the W interpolation
            if (!used[static_cast<size_t>(h)]) continue;
            const T* t = tmp.data() + h * d.OW;
            T* r = out + h * d.W;
            for (int64_t ow = 0; ow < d.OW; ++ow) {
              r[aw.i0[ow]] += aw.l0[ow] * t[ow];
              r[aw.i1[ow]] += aw.l1[ow] * t[ow];
            }
          }
        }
      });
    });
    return {gx};
  }
  const char* name() const override { return "UpsampleBilinear2dBackward"; }
};

/// torch's nearest source index (single-precision scale, as aten computes it).
int64_t nearest_index(int64_t dst, int64_t in, int64_t out) {
  if (out == in) return dst;
  const float scale = static_cast<float>(in) / static_cast<float>(out);
  return std::min(static_cast<int64_t>(std::floor(static_cast<float>(dst) * scale)), in - 1);
}

std::vector<int64_t> nearest_axis(int64_t in, int64_t out) {
  std::vector<int64_t> idx(out);
  for (int64_t i = 0; i < out; ++i) idx[i] = nearest_index(i, in, out);
  return idx;
}

struct NearestBackward final : autograd::Node {
  Dims d;
  Shape in_shape;
  std::vector<Tensor> apply(const Tensor& g_in) override {
    const Tensor gy = g_in.contiguous();
    Tensor gx = zeros(in_shape, gy.dtype());
    const std::vector<int64_t> ih = nearest_axis(d.H, d.OH), iw = nearest_axis(d.W, d.OW);
    detail::visit_float(gy.dtype(), "upsample_nearest2d backward", [&]<class T>() {
      const T* pg = gy.data<T>();
      T* px = gx.data<T>();
      parallel_for(0, d.P, plane_grain(d.OH * d.OW), [&](int64_t b, int64_t e) {
        for (int64_t p = b; p < e; ++p)
          for (int64_t oh = 0; oh < d.OH; ++oh) {
            T* row = px + (p * d.H + ih[oh]) * d.W;
            const T* g = pg + (p * d.OH + oh) * d.OW;
            for (int64_t ow = 0; ow < d.OW; ++ow) row[iw[ow]] += g[ow];
          }
      });
    });
    return {gx};
  }
  const char* name() const override { return "UpsampleNearest2dBackward"; }
};

}  // namespace

Tensor upsample_bilinear2d(const Tensor& x, int64_t out_h, int64_t out_w, bool align_corners) {
  const Dims d = resample_dims(x, out_h, out_w, "upsample_bilinear2d");
  const Tensor xc = x.detach().contiguous();
  Tensor y = empty({x.size(0), x.size(1), out_h, out_w}, x.dtype());
  detail::visit_float(x.dtype(), "upsample_bilinear2d", [&]<class T>() {
    const LinearAxis<T> ah(d.H, d.OH, align_corners), aw(d.W, d.OW, align_corners);
    const T* px = xc.data<T>();
    T* py = y.data<T>();
    const std::vector<char> used = rows_used(ah, d.H);
    parallel_for(0, d.P, plane_grain(d.OH * d.OW), [&](int64_t b, int64_t e) {
      std::vector<T> tmp(static_cast<size_t>(d.H * d.OW));
      for (int64_t p = b; p < e; ++p) {
        const T* in = px + p * d.H * d.W;
        T* out = py + p * d.OH * d.OW;
        for (int64_t h = 0; h < d.H; ++h) {  // along W
          if (!used[static_cast<size_t>(h)]) continue;
          const T* r = in + h * d.W;
          T* t = tmp.data() + h * d.OW;
          for (int64_t ow = 0; ow < d.OW; ++ow) t[ow] = aw.l0[ow] * r[aw.i0[ow]] + aw.l1[ow] * r[aw.i1[ow]];
        }
        for (int64_t oh = 0; oh < d.OH; ++oh)  // along H
          blend_rows(out + oh * d.OW, tmp.data() + ah.i0[oh] * d.OW, ah.l0[oh], tmp.data() + ah.i1[oh] * d.OW,
                     ah.l1[oh], d.OW);
      }
    });
  });
  autograd::record<BilinearBackward>(y, {x}, [&](BilinearBackward& n) {
    n.d = d;
    n.align_corners = align_corners;
    n.in_shape = x.shape();
  });
  return y;
}

Tensor upsample_nearest2d(const Tensor& x, int64_t out_h, int64_t out_w) {
  const Dims d = resample_dims(x, out_h, out_w, "upsample_nearest2d");
  const Tensor xc = x.detach().contiguous();
  Tensor y = empty({x.size(0), x.size(1), out_h, out_w}, x.dtype());
  const std::vector<int64_t> ih = nearest_axis(d.H, d.OH), iw = nearest_axis(d.W, d.OW);
  detail::visit_float(x.dtype(), "upsample_nearest2d", [&]<class T>() {
    const T* px = xc.data<T>();
    T* py = y.data<T>();
    parallel_for(0, d.P, plane_grain(d.OH * d.OW), [&](int64_t b, int64_t e) {
      for (int64_t p = b; p < e; ++p)
        for (int64_t oh = 0; oh < d.OH; ++oh) {
          const T* row = px + (p * d.H + ih[oh]) * d.W;
          T* out = py + (p * d.OH + oh) * d.OW;
          for (int64_t ow = 0; ow < d.OW; ++ow) out[ow] = row[iw[ow]];
        }
    });
  });
  autograd::record<NearestBackward>(y, {x}, [&](NearestBackward& n) {
    n.d = d;
    n.in_shape = x.shape();
  });
  return y;
}

}  // namespace kg

// max_pool2d / avg_pool2d / adaptive_avg_pool2d: plain per-plane loops (templates over float/double), split
// over the B*C planes. The window rules are torch's (aten/src/ATen/native/Pool.h semantics).
#include "core/ops/pool.h"

#include <cmath>
#include <limits>

#include "core/autograd/node.h"
#include "core/ops.h"
#include "core/ops/dispatch.h"
#include "core/parallel.h"

namespace kg {

Pool2dOptions pool2d(int64_t kernel, int64_t stride, int64_t padding, bool ceil_mode) {
  Pool2dOptions o;
  o.kernel_h = o.kernel_w = kernel;
  o.stride_h = o.stride_w = stride;
  o.pad_h = o.pad_w = padding;
  o.ceil_mode = ceil_mode;
  return o;
}

namespace {

struct Geometry {
  int64_t P = 1, H = 1, W = 1, OH = 1, OW = 1;  // planes, input and output sizes
  int64_t kh = 1, kw = 1, sh = 1, sw = 1, ph = 0, pw = 0;
};

int64_t pooled_size(int64_t in, int64_t k, int64_t s, int64_t p, bool ceil_mode) {
  const int64_t num = in + 2 * p - k + (ceil_mode ? s - 1 : 0);
  int64_t out = (num >= 0 ? num / s : -((-num + s - 1) / s)) + 1;
  // torch: the last window must start inside the input or the left padding.
  if (ceil_mode && (out - 1) * s >= in + p) --out;
  return out;
}

Geometry pool_geometry(const Tensor& x, const Pool2dOptions& o, const char* op) {
  KG_CHECK(x.dim() == 4, op, ": expected x (B, C, H, W), got ", shape_str(x.shape()));
  Geometry g;
  g.P = x.size(0) * x.size(1);
  g.H = x.size(2);
  g.W = x.size(3);
  g.kh = o.kernel_h;
  g.kw = o.kernel_w;
  g.sh = o.stride_h == 0 ? o.kernel_h : o.stride_h;
  g.sw = o.stride_w == 0 ? o.kernel_w : o.stride_w;
  g.ph = o.pad_h;
  g.pw = o.pad_w;
  KG_CHECK(g.kh >= 1 && g.kw >= 1 && g.sh >= 1 && g.sw >= 1, op, ": kernel (", g.kh, ", ", g.kw,
           ") and stride (", g.sh, ", ", g.sw, ") must be >= 1");
  KG_CHECK(g.ph >= 0 && g.pw >= 0 && 2 * g.ph <= g.kh && 2 * g.pw <= g.kw, op, ": padding (", g.ph, ", ",
           g.pw, ") must be >= 0 and at most half the kernel (", g.kh, ", ", g.kw, ")");
  g.OH = pooled_size(g.H, g.kh, g.sh, g.ph, o.ceil_mode);
  g.OW = pooled_size(g.W, g.kw, g.sw, g.pw, o.ceil_mode);
  KG_CHECK(g.OH >= 1 && g.OW >= 1, op, ": output would be empty for input ", shape_str(x.shape()),
           " with kernel (", g.kh, ", ", g.kw, "), stride (", g.sh, ", ", g.sw, "), padding (", g.ph, ", ",
           g.pw, ")");
  return g;
}

/// Runs a 4-D implementation on 3-D input by adding a batch dim of 1 (views, so autograd follows).
template <class F>
Tensor with_batch_dim(const Tensor& x, const char* op, F&& f) {
  KG_CHECK(x.dim() == 3 || x.dim() == 4, op, ": expected x (B, C, H, W) or (C, H, W), got ",
           shape_str(x.shape()));
  if (x.dim() == 4) return f(x);
  return f(x.unsqueeze(0)).squeeze(0);
}

int64_t plane_grain(int64_t plane_elems) {
  return std::max<int64_t>(1, 16384 / std::max<int64_t>(plane_elems, 1));
}

// ---- max ----

struct MaxPoolBackward final : autograd::Node {
  Tensor indices;  // (B, C, OH, OW) i64, flat index into the H*W plane
  Shape in_shape;
  std::vector<Tensor> apply(const Tensor& g_in) override {
    const Tensor g = g_in.contiguous();
    Tensor gx = zeros(in_shape, g.dtype());
    const int64_t P = in_shape[0] * in_shape[1], HW = in_shape[2] * in_shape[3];
    const int64_t OHW = indices.size(2) * indices.size(3);
    const int64_t* pi = indices.data<int64_t>();
    detail::visit_float(g.dtype(), "max_pool2d backward", [&]<class T>() {
      const T* pg = g.data<T>();
      T* px = gx.data<T>();
      parallel_for(0, P, plane_grain(HW), [&](int64_t b, int64_t e) {
        for (int64_t p = b; p < e; ++p)
          for (int64_t i = 0; i < OHW; ++i) px[p * HW + pi[p * OHW + i]] += pg[p * OHW + i];
      });
    });
    return {gx};
  }
  void release_saved() override { indices = Tensor(); }
  const char* name() const override { return "MaxPool2dBackward"; }
};

PoolWithIndices max_pool4d(const Tensor& x, const Pool2dOptions& opt) {
  const Geometry g = pool_geometry(x, opt, "max_pool2d");
  const Tensor xc = x.detach().contiguous();
  Tensor out = empty({x.size(0), x.size(1), g.OH, g.OW}, x.dtype());
  Tensor idx = empty(out.shape(), DType::i64);
  detail::visit_float(x.dtype(), "max_pool2d", [&]<class T>() {
    const T* px = xc.data<T>();
    T* po = out.data<T>();
    int64_t* pi = idx.data<int64_t>();
    parallel_for(0, g.P, plane_grain(g.H * g.W), [&](int64_t b, int64_t e) {
      for (int64_t p = b; p < e; ++p) {
        const T* in = px + p * g.H * g.W;
        for (int64_t oh = 0; oh < g.OH; ++oh) {
          const int64_t h0 = std::max<int64_t>(oh * g.sh - g.ph, 0),
                        h1 = std::min(oh * g.sh - g.ph + g.kh, g.H);
          for (int64_t ow = 0; ow < g.OW; ++ow) {
            const int64_t w0 = std::max<int64_t>(ow * g.sw - g.pw, 0),
                          w1 = std::min(ow * g.sw - g.pw + g.kw, g.W);
            T best = -std::numeric_limits<T>::infinity();
            int64_t arg = h0 * g.W + w0;
            for (int64_t h = h0; h < h1; ++h)
              for (int64_t w = w0; w < w1; ++w) {
                const T v = in[h * g.W + w];
                if (v > best || std::isnan(v)) {
                  best = v;
                  arg = h * g.W + w;
                }
              }
            const int64_t o = (p * g.OH + oh) * g.OW + ow;
            po[o] = best;
            pi[o] = arg;
          }
        }
      }
    });
  });
  autograd::record<MaxPoolBackward>(out, {x}, [&](MaxPoolBackward& n) {
    n.indices = idx;
    n.in_shape = x.shape();
  });
  return {out, idx};
}

// ---- average ----

/// Calls f(h0, h1, w0, w1, divisor) for output (oh, ow): the window clipped to the input and its divisor.
template <class F>
void avg_window(const Geometry& g, bool include_pad, int64_t oh, int64_t ow, F&& f) {
  int64_t h0 = oh * g.sh - g.ph, w0 = ow * g.sw - g.pw;
  int64_t h1 = std::min(h0 + g.kh, g.H + g.ph), w1 = std::min(w0 + g.kw, g.W + g.pw);
  const int64_t padded = (h1 - h0) * (w1 - w0);
  h0 = std::max<int64_t>(h0, 0);
  w0 = std::max<int64_t>(w0, 0);
  h1 = std::min(h1, g.H);
  w1 = std::min(w1, g.W);
  const int64_t real = std::max<int64_t>(h1 - h0, 0) * std::max<int64_t>(w1 - w0, 0);
  f(h0, h1, w0, w1, include_pad ? padded : real);
}

struct AvgPoolBackward final : autograd::Node {
  Geometry g;
  bool include_pad = true;
  Shape in_shape;
  std::vector<Tensor> apply(const Tensor& g_in) override {
    const Tensor gy = g_in.contiguous();
    Tensor gx = zeros(in_shape, gy.dtype());
    detail::visit_float(gy.dtype(), "avg_pool2d backward", [&]<class T>() {
      const T* pg = gy.data<T>();
      T* px = gx.data<T>();
      parallel_for(0, g.P, plane_grain(g.H * g.W), [&](int64_t b, int64_t e) {
        for (int64_t p = b; p < e; ++p) {
          T* out = px + p * g.H * g.W;
          for (int64_t oh = 0; oh < g.OH; ++oh)
            for (int64_t ow = 0; ow < g.OW; ++ow)
              avg_window(g, include_pad, oh, ow,
                         [&](int64_t h0, int64_t h1, int64_t w0, int64_t w1, int64_t div) {
                           if (div == 0) return;
                           const T v = pg[(p * g.OH + oh) * g.OW + ow] / static_cast<T>(div);
                           for (int64_t h = h0; h < h1; ++h)
                             for (int64_t w = w0; w < w1; ++w) out[h * g.W + w] += v;
                         });
        }
      });
    });
    return {gx};
  }
  const char* name() const override { return "AvgPool2dBackward"; }
};

Tensor avg_pool4d(const Tensor& x, const Pool2dOptions& opt) {
  const Geometry g = pool_geometry(x, opt, "avg_pool2d");
  const Tensor xc = x.detach().contiguous();
  Tensor out = empty({x.size(0), x.size(1), g.OH, g.OW}, x.dtype());
  detail::visit_float(x.dtype(), "avg_pool2d", [&]<class T>() {
    const T* px = xc.data<T>();
    T* po = out.data<T>();
    parallel_for(0, g.P, plane_grain(g.H * g.W), [&](int64_t b, int64_t e) {
      for (int64_t p = b; p < e; ++p) {
        const T* in = px + p * g.H * g.W;
        for (int64_t oh = 0; oh < g.OH; ++oh)
          for (int64_t ow = 0; ow < g.OW; ++ow)
            avg_window(g, opt.count_include_pad, oh, ow,
                       [&](int64_t h0, int64_t h1, int64_t w0, int64_t w1, int64_t div) {
                         T s = 0;
                         for (int64_t h = h0; h < h1; ++h)
                           for (int64_t w = w0; w < w1; ++w) s += in[h * g.W + w];
                         po[(p * g.OH + oh) * g.OW + ow] = div == 0 ? T(0) : s / static_cast<T>(div);
                       });
      }
    });
  });
  autograd::record<AvgPoolBackward>(out, {x}, [&](AvgPoolBackward& n) {
    n.g = g;
    n.include_pad = opt.count_include_pad;
    n.in_shape = x.shape();
  });
  return out;
}

// ---- adaptive average ----

int64_t bin_start(int64_t i, int64_t in, int64_t out) { return (i * in) / out; }
int64_t bin_end(int64_t i, int64_t in, int64_t out) { return ((i + 1) * in + out - 1) / out; }

struct AdaptiveAvgBackward final : autograd::Node {
  Shape in_shape;
  int64_t oh = 1, ow = 1;
  std::vector<Tensor> apply(const Tensor& g_in) override {
    const Tensor gy = g_in.contiguous();
    Tensor gx = zeros(in_shape, gy.dtype());
    const int64_t P = in_shape[0] * in_shape[1], H = in_shape[2], W = in_shape[3];
    detail::visit_float(gy.dtype(), "adaptive_avg_pool2d backward", [&]<class T>() {
      const T* pg = gy.data<T>();
      T* px = gx.data<T>();
      parallel_for(0, P, plane_grain(H * W), [&](int64_t b, int64_t e) {
        for (int64_t p = b; p < e; ++p)
          for (int64_t i = 0; i < oh; ++i) {
            const int64_t h0 = bin_start(i, H, oh), h1 = bin_end(i, H, oh);
            for (int64_t j = 0; j < ow; ++j) {
              const int64_t w0 = bin_start(j, W, ow), w1 = bin_end(j, W, ow);
              const T v = pg[(p * oh + i) * ow + j] / static_cast<T>((h1 - h0) * (w1 - w0));
              for (int64_t h = h0; h < h1; ++h)
                for (int64_t w = w0; w < w1; ++w) px[(p * H + h) * W + w] += v;
            }
          }
      });
    });
    return {gx};
  }
  const char* name() const override { return "AdaptiveAvgPool2dBackward"; }
};

Tensor adaptive_avg4d(const Tensor& x, int64_t oh, int64_t ow) {
  KG_CHECK(oh >= 1 && ow >= 1, "adaptive_avg_pool2d: output size (", oh, ", ", ow, ") must be >= 1");
  KG_CHECK(x.size(2) >= 1 && x.size(3) >= 1, "adaptive_avg_pool2d: empty input ", shape_str(x.shape()));
  const int64_t P = x.size(0) * x.size(1), H = x.size(2), W = x.size(3);
  const Tensor xc = x.detach().contiguous();
  Tensor out = empty({x.size(0), x.size(1), oh, ow}, x.dtype());
  detail::visit_float(x.dtype(), "adaptive_avg_pool2d", [&]<class T>() {
    const T* px = xc.data<T>();
    T* po = out.data<T>();
    parallel_for(0, P, plane_grain(H * W), [&](int64_t b, int64_t e) {
      for (int64_t p = b; p < e; ++p)
        for (int64_t i = 0; i < oh; ++i) {
          const int64_t h0 = bin_start(i, H, oh), h1 = bin_end(i, H, oh);
          for (int64_t j = 0; j < ow; ++j) {
            const int64_t w0 = bin_start(j, W, ow), w1 = bin_end(j, W, ow);
            T s = 0;
            for (int64_t h = h0; h < h1; ++h)
              for (int64_t w = w0; w < w1; ++w) s += px[(p * H + h) * W + w];
            po[(p * oh + i) * ow + j] = s / static_cast<T>((h1 - h0) * (w1 - w0));
          }
        }
    });
  });
  autograd::record<AdaptiveAvgBackward>(out, {x}, [&](AdaptiveAvgBackward& n) {
    n.in_shape = x.shape();
    n.oh = oh;
    n.ow = ow;
  });
  return out;
}

}  // namespace

PoolWithIndices max_pool2d_with_indices(const Tensor& x, const Pool2dOptions& opt) {
  KG_CHECK(x.dim() == 3 || x.dim() == 4, "max_pool2d: expected x (B, C, H, W) or (C, H, W), got ",
           shape_str(x.shape()));
  if (x.dim() == 4) return max_pool4d(x, opt);
  PoolWithIndices r = max_pool4d(x.unsqueeze(0), opt);
  return {r.values.squeeze(0), r.indices.squeeze(0)};
}

Tensor max_pool2d(const Tensor& x, const Pool2dOptions& opt) {
  return max_pool2d_with_indices(x, opt).values;
}

Tensor avg_pool2d(const Tensor& x, const Pool2dOptions& opt) {
  return with_batch_dim(x, "avg_pool2d", [&](const Tensor& x4) { return avg_pool4d(x4, opt); });
}

Tensor adaptive_avg_pool2d(const Tensor& x, int64_t out_h, int64_t out_w) {
  return with_batch_dim(x, "adaptive_avg_pool2d",
                        [&](const Tensor& x4) { return adaptive_avg4d(x4, out_h, out_w); });
}

}  // namespace kg

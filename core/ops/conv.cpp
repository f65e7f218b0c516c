// conv2d over the kernels of core/kernels/conv.h (f32) and core/kernels/ref/conv.h (f64), and the pointwise
// conv1d as one GEMM per batch (detail::batched_gemm of linalg.cpp).
#include "core/ops/conv.h"

#include <cstring>

#include "core/autograd/node.h"
#include "core/kernels/conv.h"
#include "core/kernels/ref/conv.h"
#include "core/ops.h"
#include "core/ops/dispatch.h"
#include "core/parallel.h"

namespace kg {

Conv2dOptions conv2d_opts(int64_t stride, int64_t padding, int64_t dilation) {
  Conv2dOptions o;
  o.stride_h = o.stride_w = stride;
  o.pad_h = o.pad_w = padding;
  o.dil_h = o.dil_w = dilation;
  return o;
}

namespace {

void check_same_dtype(const Tensor& t, const Tensor& x, const char* what, const char* op) {
  KG_CHECK(t.dtype() == x.dtype(), op, ": ", what, " dtype ", dtype_name(t.dtype()), " differs from x's ",
           dtype_name(x.dtype()));
}

struct Conv2dBackward final : autograd::Node {
  Tensor x, w;  // contiguous, detached; x only if w needs grad, w only if x needs grad
  Conv2dShape s;
  std::vector<Tensor> apply(const Tensor& g_in) override {
    const Tensor gy = g_in.contiguous();
    const bool need_x = needs_grad(0), need_w = needs_grad(1), need_b = needs_grad(2);
    Tensor gx, gw, gb;
    detail::visit_float(gy.dtype(), "conv2d backward", [&]<class T>() {
      if (need_x) {
        gx = empty({s.B, s.C, s.H, s.W}, gy.dtype());
        if constexpr (std::is_same_v<T, float>) {
          conv2d_backward_input(gx.data<float>(), gy.data<float>(), w.data<float>(), s);
        } else {
          ref::conv2d_backward_input_ref<T>(gx.data<T>(), gy.data<T>(), w.data<T>(), s);
        }
      }
      if (need_w) {
        gw = empty({s.O, s.C, s.KH, s.KW}, gy.dtype());
        if (need_b) gb = empty({s.O}, gy.dtype());
        T* pgb = need_b ? gb.data<T>() : nullptr;
        if constexpr (std::is_same_v<T, float>) {
          conv2d_backward_weight(gw.data<float>(), pgb, gy.data<float>(), x.data<float>(), s);
        } else {
          ref::conv2d_backward_weight_ref<T>(gw.data<T>(), pgb, gy.data<T>(), x.data<T>(), s);
        }
      }
    });
    if (need_b && !gb.defined()) gb = sum(gy, {0, 2, 3});
    return {gx, gw, gb};
  }
  void release_saved() override { x = w = Tensor(); }
  const char* name() const override { return "Conv2dBackward"; }
};

}  // namespace

Conv2dShape conv2d_shape(const Tensor& x, const Tensor& w, const Conv2dOptions& opt) {
  Conv2dShape s;
  s.B = x.size(0);
  s.C = x.size(1);
  s.H = x.size(2);
  s.W = x.size(3);
  s.O = w.size(0);
  s.KH = w.size(2);
  s.KW = w.size(3);
  s.stride_h = opt.stride_h;
  s.stride_w = opt.stride_w;
  s.pad_h = opt.pad_h;
  s.pad_w = opt.pad_w;
  s.dil_h = opt.dil_h;
  s.dil_w = opt.dil_w;
  return s;
}

Tensor conv2d(const Tensor& x, const Tensor& w, const Tensor& bias, const Conv2dOptions& opt) {
  KG_CHECK(x.dim() == 4, "conv2d: expected x (B, C, H, W), got ", shape_str(x.shape()));
  KG_CHECK(w.dim() == 4, "conv2d: expected w (O, C, KH, KW), got ", shape_str(w.shape()));
  KG_CHECK(x.size(1) == w.size(1), "conv2d: x ", shape_str(x.shape()), " has ", x.size(1), " channels but w ",
           shape_str(w.shape()), " expects ", w.size(1), " (groups = 1 only)");
  KG_CHECK(x.dtype() == DType::f32 || x.dtype() == DType::f64, "conv2d: expected f32 or f64 x, got ",
           dtype_name(x.dtype()));
  check_same_dtype(w, x, "w", "conv2d");
  if (bias.defined()) {
    check_same_dtype(bias, x, "bias", "conv2d");
    KG_CHECK(bias.dim() == 1 && bias.size(0) == w.size(0), "conv2d: bias must be (", w.size(0), "), got ",
             shape_str(bias.shape()));
  }
  const Conv2dShape s = conv2d_shape(x, w, opt);
  conv2d_check_shape(s);
  const Tensor xc = x.detach().contiguous(), wc = w.detach().contiguous();
  const Tensor bc = bias.defined() ? bias.detach().contiguous() : Tensor();
  Tensor y = empty({s.B, s.O, s.OH(), s.OW()}, x.dtype());
  detail::visit_float(x.dtype(), "conv2d", [&]<class T>() {
    const T* pb = bc.defined() ? bc.data<T>() : nullptr;
    if constexpr (std::is_same_v<T, float>) {
      conv2d_forward(y.data<float>(), xc.data<float>(), wc.data<float>(), pb, s);
    } else {
      ref::conv2d_forward_ref<T>(y.data<T>(), xc.data<T>(), wc.data<T>(), pb, s);
    }
  });
  autograd::record<Conv2dBackward>(y, {x, w, bias}, [&](Conv2dBackward& n) {
    if (w.requires_grad()) n.x = xc;
    if (x.requires_grad()) n.w = wc;
    n.s = s;
  });
  return y;
}

// ---- pointwise conv1d ----

namespace {

using detail::GemmOperand;

GemmOperand flipped(GemmOperand o) { return {!o.trans, o.ld}; }

/// A detached operand whose last two dims have a GEMM layout (a contiguous copy when needed).
Tensor gemm_ready(const Tensor& t, GemmOperand* op) {
  Tensor d = t.detach();
  if (detail::gemm_operand(d.size(-2), d.size(-1), d.stride(-2), d.stride(-1), op)) return d;
  d = d.contiguous();
  detail::gemm_operand(d.size(-2), d.size(-1), d.stride(-2), d.stride(-1), op);
  return d;
}

std::vector<int64_t> offsets(int64_t nb, int64_t step) {
  std::vector<int64_t> o(static_cast<size_t>(nb));
  for (int64_t i = 0; i < nb; ++i) o[static_cast<size_t>(i)] = i * step;
  return o;
}

struct Pointwise1dBackward final : autograd::Node {
  Tensor x, w;  // x (B, C, N), w (O, C): GEMM-ready
  GemmOperand ox, ow;
  Shape w_shape;
  std::vector<Tensor> apply(const Tensor& g_in) override {
    const Tensor gy = g_in.contiguous();
    const int64_t B = x.size(0), C = x.size(1), N = x.size(2), O = w.size(0);
    const std::vector<int64_t> off_g = offsets(B, O * N), off_x = offsets(B, x.stride(0)), zeros_b(B, 0);
    std::vector<Tensor> out(3);
    detail::visit_float(gy.dtype(), "conv1d_1x1 backward", [&]<class T>() {
      if (needs_grad(0)) {  // gx_b (C, N) = w^T (C, O) * gy_b (O, N)
        Tensor gx = empty({B, C, N}, gy.dtype());
        const std::vector<int64_t> off_c = offsets(B, C * N);
        detail::batched_gemm<T>(B, C, N, O, T(1), w.data<T>(), flipped(ow), zeros_b.data(), gy.data<T>(),
                                {false, N}, off_g.data(), T(0), gx.data<T>(), N, off_c.data());
        out[0] = gx;
      }
      if (needs_grad(1)) {  // gw (O, C) = sum_b gy_b (O, N) * x_b^T (N, C)
        Tensor gw = B == 0 ? zeros({O, C}, gy.dtype()) : empty({O, C}, gy.dtype());  // empty batch: 0
        detail::batched_gemm<T>(B, O, C, N, T(1), gy.data<T>(), {false, N}, off_g.data(), x.data<T>(),
                                flipped(ox), off_x.data(), T(0), gw.data<T>(), C, zeros_b.data());
        out[1] = gw.view(w_shape);
      }
    });
    if (needs_grad(2)) out[2] = sum(gy, {0, 2});
    return out;
  }
  void release_saved() override { x = w = Tensor(); }
  const char* name() const override { return "Conv1d1x1Backward"; }
};

}  // namespace

Tensor conv1d_1x1(const Tensor& x, const Tensor& w, const Tensor& bias) {
  KG_CHECK(x.dim() == 3, "conv1d_1x1: expected x (B, C, N), got ", shape_str(x.shape()));
  KG_CHECK(w.dim() == 2 || (w.dim() == 3 && w.size(2) == 1),
           "conv1d_1x1: expected w (O, C, 1) or (O, C), got ", shape_str(w.shape()));
  KG_CHECK(x.size(1) == w.size(1), "conv1d_1x1: x ", shape_str(x.shape()), " has ", x.size(1),
           " channels but w ", shape_str(w.shape()), " expects ", w.size(1));
  KG_CHECK(x.dtype() == DType::f32 || x.dtype() == DType::f64, "conv1d_1x1: expected f32 or f64 x, got ",
           dtype_name(x.dtype()));
  check_same_dtype(w, x, "w", "conv1d_1x1");
  const int64_t B = x.size(0), C = x.size(1), N = x.size(2), O = w.size(0);
  if (bias.defined()) {
    check_same_dtype(bias, x, "bias", "conv1d_1x1");
    KG_CHECK(bias.dim() == 1 && bias.size(0) == O, "conv1d_1x1: bias must be (", O, "), got ",
             shape_str(bias.shape()));
  }
  GemmOperand ox, ow;
  Tensor xd = gemm_ready(x, &ox);
  // A stride-0 batch (an expanded x) is fine: every batch then reads the same matrix.
  Tensor wd = gemm_ready(w.detach().reshape({O, C}), &ow);
  Tensor y = empty({B, O, N}, x.dtype());
  const std::vector<int64_t> off_x = offsets(B, xd.stride(0)), off_y = offsets(B, O * N), zeros_b(B, 0);
  detail::visit_float(x.dtype(), "conv1d_1x1", [&]<class T>() {
    T beta = T(0);
    if (bias.defined()) {  // prefill each (o, :) row with bias[o]; the GEMM adds onto it
      const Tensor bc = bias.detach().contiguous();
      const T* pb = bc.data<T>();
      T* py = y.data<T>();
      parallel_for(0, B * O, std::max<int64_t>(1, 8192 / std::max<int64_t>(N, 1)),
                   [&](int64_t r0, int64_t r1) {
                     for (int64_t r = r0; r < r1; ++r) std::fill(py + r * N, py + (r + 1) * N, pb[r % O]);
                   });
      beta = T(1);
    }
    detail::batched_gemm<T>(B, O, N, C, T(1), wd.data<T>(), ow, zeros_b.data(), xd.data<T>(), ox,
                            off_x.data(), beta, y.data<T>(), N, off_y.data());
  });
  autograd::record<Pointwise1dBackward>(y, {x, w, bias}, [&](Pointwise1dBackward& n) {
    n.x = xd;
    n.w = wd;
    n.ox = ox;
    n.ow = ow;
    n.w_shape = w.shape();
  });
  return y;
}

}  // namespace kg

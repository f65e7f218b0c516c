// Activations: forward through the kernel table for f32 (inputs made contiguous first) and the ref templates
// for f64; backward nodes save the output where the derivative is a function of it (relu, sigmoid, tanh,
// softmax), the input otherwise (mish, leaky_relu, prelu, softplus).
#include "core/ops/activation.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "core/autograd/node.h"
#include "core/kernels/kernels.h"
#include "core/kernels/ref/elementwise.h"
#include "core/ops.h"
#include "core/ops/dispatch.h"
#include "core/ops/strided.h"
#include "core/parallel.h"

namespace kg {
namespace {

using detail::visit_float;

Tensor contig(const Tensor& t) {
  NoGradGuard g;  // an implementation detail: the op records its own node on the original input
  return t.contiguous();
}

using Ref64Unary = void (*)(double*, const double*, int64_t);
using Ref64Backward = void (*)(double*, const double*, const double*, int64_t);

/// y = f(x) for contiguous x: the table entry for f32, the ref template for f64.
Tensor unary_act(const Tensor& xc, UnaryFn KernelTable::*entry, Ref64Unary ref64, const char* name) {
  Tensor y = empty(xc.shape(), xc.dtype());
  visit_float(xc.dtype(), name, [&]<class T>() {
    T* o = y.data<T>();
    const T* p = xc.data<T>();
    if constexpr (std::is_same_v<T, float>) {
      UnaryFn fn = kernels().*entry;
      run_elementwise(y.numel(), [&](int64_t b, int64_t e) { fn(o + b, p + b, e - b); });
    } else {
      run_elementwise(y.numel(), [&](int64_t b, int64_t e) { ref64(o + b, p + b, e - b); });
    }
  });
  return y;
}

/// gx = g * f'(saved) through the table's backward entry (f32) or the ref template (f64).
Tensor act_backward(const Tensor& saved, const Tensor& g_in, ActBackwardFn KernelTable::*entry,
                    Ref64Backward ref64) {
  Tensor g = contig(g_in);
  Tensor gx = empty(saved.shape(), saved.dtype());
  visit_float(saved.dtype(), "activation backward", [&]<class T>() {
    T* o = gx.data<T>();
    const T* s = saved.data<T>();
    const T* pg = g.data<T>();
    if constexpr (std::is_same_v<T, float>) {
      ActBackwardFn fn = kernels().*entry;
      run_elementwise(gx.numel(), [&](int64_t b, int64_t e) { fn(o + b, s + b, pg + b, e - b); });
    } else {
      run_elementwise(gx.numel(), [&](int64_t b, int64_t e) { ref64(o + b, s + b, pg + b, e - b); });
    }
  });
  return gx;
}

/// y = f(x) / gx = df(x, g) elementwise with plain loops (for the activations without a table entry).
template <class F>
Tensor map1(const Tensor& xc, const char* name, F f) {
  Tensor y = empty(xc.shape(), xc.dtype());
  visit_float(xc.dtype(), name, [&]<class T>() {
    T* o = y.data<T>();
    const T* p = xc.data<T>();
    run_elementwise(y.numel(), [&](int64_t b, int64_t e) {
      for (int64_t i = b; i < e; ++i) o[i] = static_cast<T>(f(p[i]));
    });
  });
  return y;
}
template <class F>
Tensor map2(const Tensor& xc, const Tensor& g_in, F f) {
  Tensor g = contig(g_in);
  Tensor gx = empty(xc.shape(), xc.dtype());
  visit_float(xc.dtype(), "activation backward", [&]<class T>() {
    T* o = gx.data<T>();
    const T* p = xc.data<T>();
    const T* pg = g.data<T>();
    run_elementwise(gx.numel(), [&](int64_t b, int64_t e) {
      for (int64_t i = b; i < e; ++i) o[i] = static_cast<T>(f(p[i], pg[i]));
    });
  });
  return gx;
}

// ---- table-backed activations ----

struct TableActBackward final : autograd::Node {
  Tensor saved;  // contiguous, detached: output (relu, sigmoid, tanh) or input (mish)
  ActBackwardFn KernelTable::*entry = nullptr;
  Ref64Backward ref64 = nullptr;
  const char* label = "";
  std::vector<Tensor> apply(const Tensor& g) override { return {act_backward(saved, g, entry, ref64)}; }
  void release_saved() override { saved = Tensor(); }
  const char* name() const override { return label; }
};

Tensor table_act(const Tensor& x, UnaryFn KernelTable::*fwd, Ref64Unary fwd64,
                 ActBackwardFn KernelTable::*bwd, Ref64Backward bwd64, bool save_output, const char* name,
                 const char* node_name) {
  visit_float(x.dtype(), name, []<class T>() {});
  Tensor xc = contig(x);
  Tensor y = unary_act(xc, fwd, fwd64, name);
  autograd::record<TableActBackward>(y, {x}, [&](TableActBackward& n) {
    n.saved = save_output ? y.detach() : xc.detach();
    n.entry = bwd;
    n.ref64 = bwd64;
    n.label = node_name;
  });
  return y;
}

}  // namespace

Tensor relu(const Tensor& x) {
  return table_act(x, &KernelTable::relu, &ref::relu_ref<double>, &KernelTable::relu_backward,
                   &ref::relu_backward_ref<double>, true, "relu", "ReluBackward");
}
Tensor sigmoid(const Tensor& x) {
  return table_act(x, &KernelTable::sigmoid, &ref::sigmoid_ref<double>, &KernelTable::sigmoid_backward,
                   &ref::sigmoid_backward_ref<double>, true, "sigmoid", "SigmoidBackward");
}
Tensor tanh(const Tensor& x) {
  return table_act(x, &KernelTable::tanh, &ref::tanh_ref<double>, &KernelTable::tanh_backward,
                   &ref::tanh_backward_ref<double>, true, "tanh", "TanhBackward");
}
Tensor mish(const Tensor& x) {
  return table_act(x, &KernelTable::mish, &ref::mish_ref<double>, &KernelTable::mish_backward,
                   &ref::mish_backward_ref<double>, false, "mish", "MishBackward");
}

// ---- leaky_relu (f32 on the kernel table), softplus (plain loops) ----

namespace {
struct LeakyReluBackward final : autograd::Node {
  Tensor x;
  double slope = 0.01;
  std::vector<Tensor> apply(const Tensor& g) override {
    const double s = slope;
    if (x.dtype() == DType::f32) {
      const Tensor gc = contig(g);
      Tensor gx = empty(x.shape(), DType::f32);
      float* o = gx.data<float>();
      const float *px = x.data<float>(), *pg = gc.data<float>();
      const ScalarBackwardFn fn = kernels().leaky_relu_backward;
      run_elementwise(gx.numel(),
                      [&](int64_t b, int64_t e) { fn(o + b, px + b, pg + b, static_cast<float>(s), e - b); });
      return {gx};
    }
    return {map2(x, g, [s](auto v, auto gv) { return v > 0 ? gv : static_cast<decltype(gv)>(s) * gv; })};
  }
  void release_saved() override { x = Tensor(); }
  const char* name() const override { return "LeakyReluBackward"; }
};
struct SoftplusBackward final : autograd::Node {
  Tensor x;
  double beta = 1.0, threshold = 20.0;
  std::vector<Tensor> apply(const Tensor& g) override {
    const double b = beta, t = threshold;
    return {map2(x, g, [b, t](auto v, auto gv) {
      using T = decltype(gv);
      const T z = static_cast<T>(b) * v;
      return z > static_cast<T>(t) ? gv : gv * ref::sigmoid_scalar_ref(z);
    })};
  }
  void release_saved() override { x = Tensor(); }
  const char* name() const override { return "SoftplusBackward"; }
};
}  // namespace

Tensor leaky_relu(const Tensor& x, double slope) {
  Tensor xc = contig(x);
  Tensor y;
  if (xc.dtype() ==
      DType::f32) {  // the SIMD table entry (the plain loop below ran scalar: 16% of RandLA-Net)
    y = empty(xc.shape(), DType::f32);
    float* o = y.data<float>();
    const float* p = xc.data<float>();
    const ScalarFn fn = kernels().leaky_relu;
    run_elementwise(y.numel(),
                    [&](int64_t b, int64_t e) { fn(o + b, p + b, static_cast<float>(slope), e - b); });
  } else {
    y = map1(xc, "leaky_relu", [slope](auto v) { return v > 0 ? v : static_cast<decltype(v)>(slope) * v; });
  }
  autograd::record<LeakyReluBackward>(y, {x}, [&](LeakyReluBackward& n) {
    n.x = xc.detach();
    n.slope = slope;
  });
  return y;
}

Tensor softplus(const Tensor& x, double beta, double threshold) {
  KG_CHECK(beta > 0, "softplus: beta must be > 0, got ", beta);
  Tensor xc = contig(x);
  Tensor y = map1(xc, "softplus", [beta, threshold](auto v) {
    using T = decltype(v);
    const T z = static_cast<T>(beta) * v;
    return z > static_cast<T>(threshold) ? v : ref::softplus_scalar_ref(z) / static_cast<T>(beta);
  });
  autograd::record<SoftplusBackward>(y, {x}, [&](SoftplusBackward& n) {
    n.x = xc.detach();
    n.beta = beta;
    n.threshold = threshold;
  });
  return y;
}

// ---- prelu ----

namespace {

/// At most this many blocks of at least 16K elements: the per-block partial sums depend on n only, not on
/// the thread count, so the weight gradient is reproducible.
constexpr int64_t kPreluBlocks = 64;

struct PreluBackward final : autograd::Node {
  Tensor x, w;           // contiguous, detached
  int64_t channels = 1;  // weight size (1 = shared)
  int64_t inner = 1;     // elements per (outer, c) row
  std::vector<Tensor> apply(const Tensor& g_in) override {
    Tensor g = contig(g_in);
    Tensor gx = needs_grad(0) ? empty(x.shape(), x.dtype()) : Tensor();
    Tensor gw;
    visit_float(x.dtype(), "prelu backward", [&]<class T>() {
      const T* px = x.data<T>();
      const T* pw = w.data<T>();
      const T* pg = g.data<T>();
      T* pgx = gx.defined() ? gx.data<T>() : nullptr;
      const int64_t n = x.numel(), C = channels, in = inner;
      const int64_t nb = std::clamp<int64_t>(n / 16384, 1, kPreluBlocks);
      std::vector<double> partial(static_cast<size_t>(nb * C), 0.0);
      parallel_for(0, nb, 1, [&](int64_t b0, int64_t b1) {
        for (int64_t blk = b0; blk < b1; ++blk) {
          const int64_t s = n * blk / nb, e = n * (blk + 1) / nb;
          double* acc = partial.data() + blk * C;
          for (int64_t i = s; i < e; ++i) {
            const int64_t c = C == 1 ? 0 : (i / in) % C;
            const T v = px[i];
            if (pgx) pgx[i] = v > T(0) ? pg[i] : pw[c] * pg[i];
            if (!(v > T(0))) acc[c] += static_cast<double>(v) * static_cast<double>(pg[i]);
          }
        }
      });
      if (needs_grad(1)) {
        gw = empty(w.shape(), w.dtype());
        T* po = gw.data<T>();
        for (int64_t c = 0; c < C; ++c) {
          double s = 0.0;
          for (int64_t blk = 0; blk < nb; ++blk) s += partial[static_cast<size_t>(blk * C + c)];
          po[c] = static_cast<T>(s);
        }
      }
    });
    return {gx, gw};
  }
  void release_saved() override { x = w = Tensor(); }
  const char* name() const override { return "PreluBackward"; }
};

}  // namespace

Tensor prelu(const Tensor& x, const Tensor& weight) {
  KG_CHECK(x.dtype() == weight.dtype(), "prelu: x is ", dtype_name(x.dtype()), " but weight is ",
           dtype_name(weight.dtype()));
  const int64_t C = weight.numel();
  KG_CHECK(weight.dim() <= 1, "prelu: weight must be (C,) or a single value, got shape ",
           shape_str(weight.shape()));
  if (C != 1) {
    KG_CHECK(x.dim() >= 2 && x.size(1) == C, "prelu: weight has ", C, " values but x of shape ",
             shape_str(x.shape()),
             x.dim() >= 2 ? str(" has ", x.size(1), " channels (dim 1)") : std::string(" has no channel dim"),
             "; expected 1 or the channel count");
  }
  int64_t inner = 1;
  for (int64_t d = 2; d < x.dim(); ++d) inner *= x.size(d);
  Tensor xc = contig(x), wc = contig(weight);
  Tensor y = empty(x.shape(), x.dtype());
  visit_float(x.dtype(), "prelu", [&]<class T>() {
    const T* px = xc.data<T>();
    const T* pw = wc.data<T>();
    T* py = y.data<T>();
    run_elementwise(y.numel(), [&](int64_t s, int64_t e) {
      for (int64_t i = s; i < e; ++i) {
        const T v = px[i];
        py[i] = v > T(0) ? v : pw[C == 1 ? 0 : (i / inner) % C] * v;
      }
    });
  });
  autograd::record<PreluBackward>(y, {x, weight}, [&](PreluBackward& n) {
    n.x = xc.detach();
    n.w = wc.detach();
    n.channels = C;
    n.inner = inner;
  });
  return y;
}

// ---- softmax / log_softmax ----

namespace {

// Vector helpers over n contiguous elements: the kernel table for f32, the ref templates for f64.
inline float v_max(const float* x, int64_t n) { return kernels().max(x, n); }
inline double v_max(const double* x, int64_t n) { return ref::max_ref(x, n); }
inline float v_sum(const float* x, int64_t n) { return kernels().sum(x, n); }
inline double v_sum(const double* x, int64_t n) { return ref::sum_ref(x, n); }
inline void v_exp(float* y, const float* x, int64_t n) { kernels().exp(y, x, n); }
inline void v_exp(double* y, const double* x, int64_t n) { ref::exp_ref(y, x, n); }
inline void v_log(float* y, const float* x, int64_t n) { kernels().log(y, x, n); }
inline void v_log(double* y, const double* x, int64_t n) { ref::log_ref(y, x, n); }
inline void v_add(float* y, const float* a, const float* b, int64_t n) { kernels().add(y, a, b, n); }
inline void v_add(double* y, const double* a, const double* b, int64_t n) { ref::add_ref(y, a, b, n); }
inline void v_sub(float* y, const float* a, const float* b, int64_t n) { kernels().sub(y, a, b, n); }
inline void v_sub(double* y, const double* a, const double* b, int64_t n) { ref::sub_ref(y, a, b, n); }
inline void v_mul(float* y, const float* a, const float* b, int64_t n) { kernels().mul(y, a, b, n); }
inline void v_mul(double* y, const double* a, const double* b, int64_t n) { ref::mul_ref(y, a, b, n); }
inline void v_maximum(float* y, const float* a, const float* b, int64_t n) { kernels().maximum(y, a, b, n); }
inline void v_maximum(double* y, const double* a, const double* b, int64_t n) {
  ref::maximum_ref(y, a, b, n);
}

using detail::Layout3;
using detail::layout_around;

// Short rows over the last dim (inner == 1) are processed in blocks of about this many elements.
constexpr int64_t kRowBlock = 4096;
// Otherwise a (D, J) tile of columns is processed at a time with J about this many elements / D (a multiple
// of 16 in [16, 1024]): the tile of x and y stays in L2 across the max, exp-sum and normalise passes.
constexpr int64_t kTileElems = 16384;
constexpr int64_t kMaxTileCols = 1024;

int64_t tile_cols(int64_t D, int64_t I) {
  const int64_t j = std::clamp<int64_t>(kTileElems / std::max<int64_t>(D, 1) / 16 * 16, 16, kMaxTileCols);
  return std::min(j, I);
}

/// Softmax of a (D, J) tile whose rows are `ld` apart: y and x may be the same memory. mx, sm, tmp: J
/// scratch.
template <class T>
void softmax_tile(T* y, const T* x, int64_t D, int64_t ld, int64_t J, bool log, T* mx, T* sm, T* tmp) {
  std::copy(x, x + J, mx);
  for (int64_t d = 1; d < D; ++d) v_maximum(mx, mx, x + d * ld, J);  // NaN propagates
  std::fill(sm, sm + J, T(0));
  for (int64_t d = 0; d < D; ++d) {
    T* yr = y + d * ld;
    v_sub(yr, x + d * ld, mx, J);
    T* e = log ? tmp : yr;
    v_exp(e, yr, J);
    v_add(sm, sm, e, J);
  }
  if (log) {
    v_log(sm, sm, J);
    for (int64_t d = 0; d < D; ++d) v_sub(y + d * ld, y + d * ld, sm, J);
  } else {
    for (int64_t j = 0; j < J; ++j) sm[j] = T(1) / sm[j];
    for (int64_t d = 0; d < D; ++d) v_mul(y + d * ld, y + d * ld, sm, J);
  }
}

/// Backward of softmax_tile: gx from y and g, all (D, J) tiles with rows `ld` apart (gx may be g); sm, tmp: J
/// scratch.
template <class T>
void softmax_backward_tile(T* gx, const T* y, const T* g, int64_t D, int64_t ld, int64_t J, bool log, T* sm,
                           T* tmp) {
  std::fill(sm, sm + J, T(0));
  for (int64_t d = 0; d < D; ++d) {
    if (log) {
      v_add(sm, sm, g + d * ld, J);
    } else {
      v_mul(tmp, g + d * ld, y + d * ld, J);
      v_add(sm, sm, tmp, J);
    }
  }
  for (int64_t d = 0; d < D; ++d) {
    T* o = gx + d * ld;
    if (log) {  // via tmp: gx may alias g
      v_exp(tmp, y + d * ld, J);
      v_mul(tmp, tmp, sm, J);
      v_sub(o, g + d * ld, tmp, J);
    } else {
      v_sub(o, g + d * ld, sm, J);
      v_mul(o, o, y + d * ld, J);
    }
  }
}

/// dst (D, R) = src (R, D) transposed, and back.
template <class T>
void to_columns(T* dst, const T* src, int64_t R, int64_t D) {
  for (int64_t r = 0; r < R; ++r)
    for (int64_t d = 0; d < D; ++d) dst[d * R + r] = src[r * D + d];
}
template <class T>
void to_rows(T* dst, const T* src, int64_t R, int64_t D) {
  for (int64_t r = 0; r < R; ++r)
    for (int64_t d = 0; d < D; ++d) dst[r * D + d] = src[d * R + r];
}

/// Rows at most this long (softmax over K = 16 neighbours): f32 runs the kernel table's softmax_rows (a row
/// in a few vectors; the transposing path below was 12% of RandLA-Net's forward + backward at 2,048 points);
/// f64 transposes blocks of kRowBlock elements so the reductions run as elementwise ops across rows.
constexpr int64_t kShortRow = 64;

/// y = softmax or log_softmax of contiguous x over the middle dim of (outer, d, inner).
template <class T>
void softmax_forward(T* y, const T* x, const Layout3& l, bool log) {
  const int64_t D = l.d, I = l.inner;
  if constexpr (std::is_same_v<T, float>) {
    if (I == 1 && D <= kShortRow) {
      const SoftmaxRowsFn fn = kernels().softmax_rows;
      parallel_for(0, l.outer, std::max<int64_t>(1, 32768 / D),
                   [&](int64_t r0, int64_t r1) { fn(y + r0 * D, x + r0 * D, r1 - r0, D, log); });
      return;
    }
  }
  if (I == 1 && D <= kShortRow) {
    const int64_t R = std::max<int64_t>(16, kRowBlock / D), blocks = (l.outer + R - 1) / R;
    parallel_for(0, blocks, std::max<int64_t>(1, 32768 / (R * D)), [&](int64_t b0, int64_t b1) {
      std::vector<T> buf(static_cast<size_t>(R * D + 3 * R));
      T *cols = buf.data(), *mx = cols + R * D, *sm = mx + R, *tmp = sm + R;
      for (int64_t b = b0; b < b1; ++b) {
        const int64_t r0 = b * R, n = std::min(l.outer, r0 + R) - r0;
        to_columns(cols, x + r0 * D, n, D);
        softmax_tile(cols, cols, D, n, n, log, mx, sm, tmp);
        to_rows(y + r0 * D, cols, n, D);
      }
    });
    return;
  }
  if (I == 1) {
    parallel_for(0, l.outer, std::max<int64_t>(1, 32768 / D), [&](int64_t r0, int64_t r1) {
      std::vector<T> e(log ? static_cast<size_t>(D) : 0);
      for (int64_t r = r0; r < r1; ++r) {
        const T* xr = x + r * D;
        T* yr = y + r * D;
        const T m = v_max(xr, D);
        for (int64_t i = 0; i < D; ++i) yr[i] = xr[i] - m;
        if (log) {
          v_exp(e.data(), yr, D);
          const T ls = std::log(v_sum(e.data(), D));
          for (int64_t i = 0; i < D; ++i) yr[i] -= ls;
        } else {
          v_exp(yr, yr, D);
          const T inv = T(1) / v_sum(yr, D);
          for (int64_t i = 0; i < D; ++i) yr[i] *= inv;
        }
      }
    });
    return;
  }
  const int64_t J0 = tile_cols(D, I), tiles = (I + J0 - 1) / J0;
  parallel_for(0, l.outer * tiles, std::max<int64_t>(1, 32768 / (D * J0)), [&](int64_t t0, int64_t t1) {
    std::vector<T> buf(static_cast<size_t>(3 * J0));
    for (int64_t t = t0; t < t1; ++t) {
      const int64_t o = t / tiles, j0 = (t % tiles) * J0, J = std::min(J0, I - j0);
      softmax_tile(y + o * D * I + j0, x + o * D * I + j0, D, I, J, log, buf.data(), buf.data() + J0,
                   buf.data() + 2 * J0);
    }
  });
}

/// softmax: gx = y * (g - sum_d(g * y)); log_softmax: gx = g - e^y * sum_d(g). All contiguous.
template <class T>
void softmax_backward(T* gx, const T* y, const T* g, const Layout3& l, bool log) {
  const int64_t D = l.d, I = l.inner;
  if constexpr (std::is_same_v<T, float>) {
    if (I == 1 && D <= kShortRow) {
      const SoftmaxRowsBackwardFn fn = kernels().softmax_rows_backward;
      parallel_for(0, l.outer, std::max<int64_t>(1, 32768 / D),
                   [&](int64_t r0, int64_t r1) { fn(gx + r0 * D, y + r0 * D, g + r0 * D, r1 - r0, D, log); });
      return;
    }
  }
  if (I == 1 && D <= kShortRow) {
    const int64_t R = std::max<int64_t>(16, kRowBlock / D), blocks = (l.outer + R - 1) / R;
    parallel_for(0, blocks, std::max<int64_t>(1, 32768 / (R * D)), [&](int64_t b0, int64_t b1) {
      std::vector<T> buf(static_cast<size_t>(2 * R * D + 2 * R));
      T *yc = buf.data(), *gc = yc + R * D, *sm = gc + R * D, *tmp = sm + R;
      for (int64_t b = b0; b < b1; ++b) {
        const int64_t r0 = b * R, n = std::min(l.outer, r0 + R) - r0;
        to_columns(yc, y + r0 * D, n, D);
        to_columns(gc, g + r0 * D, n, D);
        softmax_backward_tile(gc, yc, gc, D, n, n, log, sm, tmp);
        to_rows(gx + r0 * D, gc, n, D);
      }
    });
    return;
  }
  if (I == 1) {
    parallel_for(0, l.outer, std::max<int64_t>(1, 32768 / D), [&](int64_t r0, int64_t r1) {
      for (int64_t r = r0; r < r1; ++r) {
        const T* yr = y + r * D;
        const T* gr = g + r * D;
        T* o = gx + r * D;
        if (log) {
          const T s = v_sum(gr, D);
          v_exp(o, yr, D);
          for (int64_t i = 0; i < D; ++i) o[i] = gr[i] - o[i] * s;
        } else {
          v_mul(o, gr, yr, D);
          const T s = v_sum(o, D);
          for (int64_t i = 0; i < D; ++i) o[i] = yr[i] * (gr[i] - s);
        }
      }
    });
    return;
  }
  const int64_t J0 = tile_cols(D, I), tiles = (I + J0 - 1) / J0;
  parallel_for(0, l.outer * tiles, std::max<int64_t>(1, 32768 / (D * J0)), [&](int64_t t0, int64_t t1) {
    std::vector<T> buf(static_cast<size_t>(2 * J0));
    for (int64_t t = t0; t < t1; ++t) {
      const int64_t o = t / tiles, j0 = (t % tiles) * J0, J = std::min(J0, I - j0);
      const int64_t base = o * D * I + j0;
      softmax_backward_tile(gx + base, y + base, g + base, D, I, J, log, buf.data(), buf.data() + J0);
    }
  });
}

struct SoftmaxBackward final : autograd::Node {
  Tensor y;  // contiguous output, detached
  Layout3 layout;
  bool log = false;
  std::vector<Tensor> apply(const Tensor& g_in) override {
    Tensor g = contig(g_in);
    Tensor gx = empty(y.shape(), y.dtype());
    visit_float(y.dtype(), name(),
                [&]<class T>() { softmax_backward<T>(gx.data<T>(), y.data<T>(), g.data<T>(), layout, log); });
    return {gx};
  }
  void release_saved() override { y = Tensor(); }
  const char* name() const override { return log ? "LogSoftmaxBackward" : "SoftmaxBackward"; }
};

Tensor softmax_impl(const Tensor& x, int64_t dim_in, bool log) {
  const char* name = log ? "log_softmax" : "softmax";
  visit_float(x.dtype(), name, []<class T>() {});
  if (x.dim() == 0) return softmax_impl(x.reshape({1}), 0, log).reshape({});
  const int64_t dim = normalize_dim(dim_in, x.dim(), name);
  const Layout3 l = layout_around(x.shape(), dim);
  Tensor xc = contig(x);
  Tensor y = empty(x.shape(), x.dtype());
  if (y.numel() > 0) {
    visit_float(x.dtype(), name, [&]<class T>() { softmax_forward<T>(y.data<T>(), xc.data<T>(), l, log); });
  }
  autograd::record<SoftmaxBackward>(y, {x}, [&](SoftmaxBackward& n) {
    n.y = y.detach();
    n.layout = l;
    n.log = log;
  });
  return y;
}

}  // namespace

Tensor softmax(const Tensor& x, int64_t dim) { return softmax_impl(x, dim, false); }
Tensor log_softmax(const Tensor& x, int64_t dim) { return softmax_impl(x, dim, true); }

}  // namespace kg

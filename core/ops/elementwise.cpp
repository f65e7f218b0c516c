// Elementwise ops: forward through the kernel table (f32, contiguous) or strided loops (broadcasting, other
// dtypes, f64 via the ref templates' semantics), and their backward nodes.
#include "core/ops/elementwise.h"

#include <cmath>
#include <limits>

#include "core/autograd/node.h"
#include "core/kernels/kernels.h"
#include "core/kernels/ref/elementwise.h"
#include "core/ops.h"
#include "core/ops/dispatch.h"
#include "core/ops/strided.h"

namespace kg {
namespace detail {

Shape broadcast_strides(const Tensor& t, const Shape& target) {
  Shape st(target.size(), 0);
  const size_t off = target.size() - t.shape().size();
  for (size_t i = 0; i < t.shape().size(); ++i)
    st[i + off] = (t.shape()[i] == 1 && target[i + off] != 1) ? 0 : t.strides()[i];
  return st;
}

}  // namespace detail

namespace {

using detail::broadcast_strides;
using detail::StridedLoop;
using detail::visit_dtype;
using detail::visit_float;

void check_same_dtype(const Tensor& a, const Tensor& b, const char* op) {
  KG_CHECK(a.dtype() == b.dtype(), op, ": dtypes differ (", dtype_name(a.dtype()), " vs ",
           dtype_name(b.dtype()), "); convert one with .to()");
}

/// out[i] = f(a[i], b[i]) with broadcasting; out is contiguous with the broadcast shape.
/// Calls row(o, x, y, strides, len) for every inner row of out = op(a, b) with broadcasting (out contiguous).
template <class TO, class TA, class TB, class Row>
void binary_rows(const Tensor& out, const Tensor& a, const Tensor& b, Row row) {
  const Shape sa = broadcast_strides(a, out.shape()), sb = broadcast_strides(b, out.shape());
  StridedLoop<3> loop(out.shape(), {&out.strides(), &sa, &sb});
  TO* po = out.data<TO>();
  const TA* pa = a.data<TA>();
  const TB* pb = b.data<TB>();
  loop.run([&](const std::array<int64_t, 3>& off, const std::array<int64_t, 3>& st, int64_t len) {
    row(po + off[0], pa + off[1], pb + off[2], st, len);
  });
}

template <class TO, class TA, class TB, class F>
void binary_map(const Tensor& out, const Tensor& a, const Tensor& b, F f) {
  binary_rows<TO, TA, TB>(
      out, a, b, [&](TO* o, const TA* x, const TB* y, const std::array<int64_t, 3>& st, int64_t len) {
        if (st[0] == 1 && st[1] == 1 && st[2] == 1) {
          for (int64_t i = 0; i < len; ++i) o[i] = f(x[i], y[i]);
        } else if (st[0] == 1 && st[1] == 1 && st[2] == 0) {
          const TB yv = *y;
          for (int64_t i = 0; i < len; ++i) o[i] = f(x[i], yv);
        } else if (st[0] == 1 && st[1] == 0 && st[2] == 1) {
          const TA xv = *x;
          for (int64_t i = 0; i < len; ++i) o[i] = f(xv, y[i]);
        } else {
          for (int64_t i = 0; i < len; ++i) o[i * st[0]] = f(x[i * st[1]], y[i * st[2]]);
        }
      });
}

/// out[i] = f(x[i]); out contiguous with x's shape.
template <class TO, class TX, class F>
void unary_map(const Tensor& out, const Tensor& x, F f) {
  StridedLoop<2> loop(out.shape(), {&out.strides(), &x.strides()});
  TO* po = out.data<TO>();
  const TX* px = x.data<TX>();
  loop.run([&](const std::array<int64_t, 2>& off, const std::array<int64_t, 2>& st, int64_t len) {
    TO* o = po + off[0];
    const TX* s = px + off[1];
    if (st[0] == 1 && st[1] == 1) {
      for (int64_t i = 0; i < len; ++i) o[i] = f(s[i]);
    } else {
      for (int64_t i = 0; i < len; ++i) o[i * st[0]] = f(s[i * st[1]]);
    }
  });
}

enum class Bin { add, sub, mul, div, max, min };

template <class T>
T apply_bin(Bin op, T x, T y) {
  switch (op) {
    case Bin::add: return x + y;
    case Bin::sub: return x - y;
    case Bin::mul: return x * y;
    case Bin::div: return x / y;
    case Bin::max: return ref::max_scalar_ref(x, y);
    case Bin::min: return ref::min_scalar_ref(x, y);
  }
  return x;
}

BinaryFn table_fn(Bin op) {
  const KernelTable& k = kernels();
  switch (op) {
    case Bin::add: return k.add;
    case Bin::sub: return k.sub;
    case Bin::mul: return k.mul;
    case Bin::div: return k.div;
    case Bin::max: return k.maximum;
    case Bin::min: return k.minimum;
  }
  return nullptr;
}

Tensor binary_forward(Bin op, const Tensor& a, const Tensor& b, const char* name) {
  check_same_dtype(a, b, name);
  const Shape shape = broadcast_shapes(a.shape(), b.shape());
  Tensor out = empty(shape, a.dtype());
  if (a.dtype() == DType::f32 && a.shape() == shape && b.shape() == shape && a.is_contiguous() &&
      b.is_contiguous()) {
    BinaryFn fn = table_fn(op);
    float* o = out.data<float>();
    const float* x = a.data<float>();
    const float* y = b.data<float>();
    run_elementwise(out.numel(), [&](int64_t s, int64_t e) { fn(o + s, x + s, y + s, e - s); });
    return out;
  }
  if (a.dtype() == DType::f32) {
    // Broadcast or strided f32: contiguous inner rows go to the SIMD table, rows against one broadcast value
    // to add_scalar / mul_scalar (x - y as x + (-y), which IEEE defines it to be; y op x only where op
    // commutes), the rest through the plain loop (the loop with its switch per element was 3.5% of a
    // training step).
    const BinaryFn fn = table_fn(op);
    const KernelTable& k = kernels();
    const ScalarFn by_scalar = op == Bin::add || op == Bin::sub ? k.add_scalar
                               : op == Bin::mul                 ? k.mul_scalar
                                                                : nullptr;
    const bool commutes = op == Bin::add || op == Bin::mul;
    binary_rows<float, float, float>(
        out, a, b,
        [&](float* o, const float* x, const float* y, const std::array<int64_t, 3>& st, int64_t len) {
          if (st[0] == 1 && st[1] == 1 && st[2] == 1) {
            fn(o, x, y, len);
          } else if (by_scalar && st[0] == 1 && st[1] == 1 && st[2] == 0) {
            by_scalar(o, x, op == Bin::sub ? -*y : *y, len);
          } else if (by_scalar && commutes && st[0] == 1 && st[1] == 0 && st[2] == 1) {
            by_scalar(o, y, *x, len);
          } else {
            for (int64_t i = 0; i < len; ++i) o[i * st[0]] = apply_bin(op, x[i * st[1]], y[i * st[2]]);
          }
        });
    return out;
  }
  visit_dtype(a.dtype(), [&]<class T>() {
    if constexpr (std::is_same_v<T, bool>) {
      KG_FAIL(name, ": arithmetic on bool tensors is not supported");
    } else {
      binary_map<T, T, T>(out, a, b, [op](T x, T y) { return apply_bin(op, x, y); });
    }
  });
  return out;
}

// ---- backward nodes ----

struct AddBackward final : autograd::Node {
  std::vector<Tensor> apply(const Tensor& g) override { return {g, g}; }
  const char* name() const override { return "AddBackward"; }
};
struct SubBackward final : autograd::Node {
  std::vector<Tensor> apply(const Tensor& g) override { return {g, needs_grad(1) ? neg(g) : Tensor()}; }
  const char* name() const override { return "SubBackward"; }
};
struct MulBackward final : autograd::Node {
  Tensor a, b;
  std::vector<Tensor> apply(const Tensor& g) override {
    return {needs_grad(0) ? mul(g, b) : Tensor(), needs_grad(1) ? mul(g, a) : Tensor()};
  }
  void release_saved() override { a = b = Tensor(); }
  const char* name() const override { return "MulBackward"; }
};
struct DivBackward final : autograd::Node {
  Tensor b, y;  // y = a / b
  std::vector<Tensor> apply(const Tensor& g) override {
    Tensor ga = div(g, b);
    return {needs_grad(0) ? ga : Tensor(), needs_grad(1) ? neg(mul(ga, y)) : Tensor()};
  }
  void release_saved() override { b = y = Tensor(); }
  const char* name() const override { return "DivBackward"; }
};
struct MaxMinBackward final : autograd::Node {
  Tensor take_a;  // b8 mask, broadcast shape: where the output came from a
  std::vector<Tensor> apply(const Tensor& g) override {
    Tensor z = zeros({}, g.dtype());
    return {needs_grad(0) ? where(take_a, g, z) : Tensor(), needs_grad(1) ? where(take_a, z, g) : Tensor()};
  }
  void release_saved() override { take_a = Tensor(); }
  const char* name() const override { return "MaxMinBackward"; }
};
struct ScaleBackward final : autograd::Node {  // y = x * s (+ c)
  double s = 1.0;
  std::vector<Tensor> apply(const Tensor& g) override { return {s == 1.0 ? g : mul(g, s)}; }
  const char* name() const override { return "ScaleBackward"; }
};

}  // namespace

// ---- binary ----

Tensor add(const Tensor& a, const Tensor& b) {
  Tensor out = binary_forward(Bin::add, a, b, "add");
  autograd::record<AddBackward>(out, {a, b});
  return out;
}
Tensor sub(const Tensor& a, const Tensor& b) {
  Tensor out = binary_forward(Bin::sub, a, b, "sub");
  autograd::record<SubBackward>(out, {a, b});
  return out;
}
Tensor mul(const Tensor& a, const Tensor& b) {
  Tensor out = binary_forward(Bin::mul, a, b, "mul");
  autograd::record<MulBackward>(out, {a, b}, [&](MulBackward& n) {
    if (b.requires_grad() || a.requires_grad()) {
      n.a = a.detach();
      n.b = b.detach();
    }
  });
  return out;
}
Tensor div(const Tensor& a, const Tensor& b) {
  Tensor out = binary_forward(Bin::div, a, b, "div");
  autograd::record<DivBackward>(out, {a, b}, [&](DivBackward& n) {
    n.b = b.detach();
    n.y = out.detach();
  });
  return out;
}
Tensor maximum(const Tensor& a, const Tensor& b) {
  Tensor out = binary_forward(Bin::max, a, b, "maximum");
  autograd::record<MaxMinBackward>(out, {a, b}, [&](MaxMinBackward& n) { n.take_a = ge(a, b); });
  return out;
}
Tensor minimum(const Tensor& a, const Tensor& b) {
  Tensor out = binary_forward(Bin::min, a, b, "minimum");
  autograd::record<MaxMinBackward>(out, {a, b}, [&](MaxMinBackward& n) { n.take_a = le(a, b); });
  return out;
}

// ---- with a scalar ----

namespace {
Tensor affine(const Tensor& x, double scale, double shift, const char* name) {
  Tensor out = empty(x.shape(), x.dtype());
  if (x.dtype() == DType::f32 && x.is_contiguous()) {
    const KernelTable& k = kernels();
    float* o = out.data<float>();
    const float* p = x.data<float>();
    const float s = static_cast<float>(scale), c = static_cast<float>(shift);
    run_elementwise(out.numel(), [&](int64_t b, int64_t e) {
      if (scale == 1.0) {
        k.add_scalar(o + b, p + b, c, e - b);
      } else if (shift == 0.0) {
        k.mul_scalar(o + b, p + b, s, e - b);
      } else {
        for (int64_t i = b; i < e; ++i) o[i] = p[i] * s + c;
      }
    });
  } else {
    visit_dtype(x.dtype(), [&]<class T>() {
      if constexpr (std::is_same_v<T, bool>) {
        KG_FAIL(name, ": arithmetic on bool tensors is not supported");
      } else {
        const T s = static_cast<T>(scale), c = static_cast<T>(shift);
        if (scale == 1.0) {
          unary_map<T, T>(out, x, [c](T v) { return static_cast<T>(v + c); });
        } else {
          unary_map<T, T>(out, x, [s, c](T v) { return static_cast<T>(v * s + c); });
        }
      }
    });
  }
  autograd::record<ScaleBackward>(out, {x}, [&](ScaleBackward& n) { n.s = scale; });
  return out;
}
}  // namespace

Tensor add(const Tensor& a, double s) { return affine(a, 1.0, s, "add"); }
Tensor sub(const Tensor& a, double s) { return affine(a, 1.0, -s, "sub"); }
Tensor mul(const Tensor& a, double s) { return affine(a, s, 0.0, "mul"); }
Tensor div(const Tensor& a, double s) {
  // Divide for real (not multiply by 1/s) so results match a / s exactly, as PyTorch's do.
  return div(a, scalar_tensor(s, a.dtype()));
}
Tensor rsub(double s, const Tensor& a) { return affine(a, -1.0, s, "rsub"); }
Tensor neg(const Tensor& x) { return affine(x, -1.0, 0.0, "neg"); }

// ---- unary math ----

namespace {

struct ExpBackward final : autograd::Node {
  Tensor y;
  std::vector<Tensor> apply(const Tensor& g) override { return {mul(g, y)}; }
  void release_saved() override { y = Tensor(); }
  const char* name() const override { return "ExpBackward"; }
};
struct LogBackward final : autograd::Node {
  Tensor x;
  std::vector<Tensor> apply(const Tensor& g) override { return {div(g, x)}; }
  void release_saved() override { x = Tensor(); }
  const char* name() const override { return "LogBackward"; }
};
struct SqrtBackward final : autograd::Node {
  Tensor y;
  std::vector<Tensor> apply(const Tensor& g) override { return {div(g, mul(y, 2.0))}; }
  void release_saved() override { y = Tensor(); }
  const char* name() const override { return "SqrtBackward"; }
};
struct AbsBackward final : autograd::Node {
  Tensor x;
  std::vector<Tensor> apply(const Tensor& g) override { return {mul(g, sign(x))}; }
  void release_saved() override { x = Tensor(); }
  const char* name() const override { return "AbsBackward"; }
};
struct PowBackward final : autograd::Node {
  Tensor x;
  double p = 1.0;
  std::vector<Tensor> apply(const Tensor& g) override { return {mul(g, mul(pow(x, p - 1.0), p))}; }
  void release_saved() override { x = Tensor(); }
  const char* name() const override { return "PowBackward"; }
};
struct MaskBackward final : autograd::Node {  // gradient passes where mask
  Tensor mask;
  std::vector<Tensor> apply(const Tensor& g) override { return {where(mask, g, zeros({}, g.dtype()))}; }
  void release_saved() override { mask = Tensor(); }
  const char* name() const override { return "ClampBackward"; }
};

/// y = f(x) for floating tensors: the table entry for contiguous f32, else the scalar function.
template <class Scalar>
Tensor unary_float(const Tensor& x, UnaryFn KernelTable::*entry, Scalar f, const char* name) {
  Tensor out = empty(x.shape(), x.dtype());
  visit_float(x.dtype(), name, [&]<class T>() {
    if constexpr (std::is_same_v<T, float>) {
      if (x.is_contiguous()) {
        UnaryFn fn = kernels().*entry;
        float* o = out.data<float>();
        const float* p = x.data<float>();
        run_elementwise(out.numel(), [&](int64_t b, int64_t e) { fn(o + b, p + b, e - b); });
        return;
      }
    }
    unary_map<T, T>(out, x, [&](T v) { return static_cast<T>(f(v)); });
  });
  return out;
}

}  // namespace

Tensor exp(const Tensor& x) {
  Tensor y = unary_float(
      x, &KernelTable::exp, [](auto v) { return std::exp(v); }, "exp");
  autograd::record<ExpBackward>(y, {x}, [&](ExpBackward& n) { n.y = y.detach(); });
  return y;
}
Tensor log(const Tensor& x) {
  Tensor y = unary_float(
      x, &KernelTable::log, [](auto v) { return std::log(v); }, "log");
  autograd::record<LogBackward>(y, {x}, [&](LogBackward& n) { n.x = x.detach(); });
  return y;
}
Tensor sqrt(const Tensor& x) {
  Tensor y = unary_float(
      x, &KernelTable::sqrt, [](auto v) { return std::sqrt(v); }, "sqrt");
  autograd::record<SqrtBackward>(y, {x}, [&](SqrtBackward& n) { n.y = y.detach(); });
  return y;
}
Tensor abs(const Tensor& x) {
  Tensor y = unary_float(
      x, &KernelTable::abs, [](auto v) { return std::fabs(v); }, "abs");
  autograd::record<AbsBackward>(y, {x}, [&](AbsBackward& n) { n.x = x.detach(); });
  return y;
}
Tensor sign(const Tensor& x) {
  Tensor y = empty(x.shape(), x.dtype());
  visit_float(x.dtype(), "sign", [&]<class T>() {
    unary_map<T, T>(y, x, [](T v) { return static_cast<T>((T(0) < v) - (v < T(0))); });
  });
  return y;
}
Tensor pow(const Tensor& x, double p) {
  if (p == 1.0) return mul(x, 1.0);
  Tensor y = empty(x.shape(), x.dtype());
  visit_float(x.dtype(), "pow", [&]<class T>() {
    if (p == 2.0) {
      unary_map<T, T>(y, x, [](T v) { return v * v; });
    } else {
      const T pt = static_cast<T>(p);
      unary_map<T, T>(y, x, [pt](T v) { return std::pow(v, pt); });
    }
  });
  autograd::record<PowBackward>(y, {x}, [&](PowBackward& n) {
    n.x = x.detach();
    n.p = p;
  });
  return y;
}
Tensor square(const Tensor& x) { return pow(x, 2.0); }

Tensor clamp(const Tensor& x, double lo, double hi) {
  KG_CHECK(!(lo > hi), "clamp: lo (", lo, ") > hi (", hi, ")");
  Tensor y = empty(x.shape(), x.dtype());
  visit_float(x.dtype(), "clamp", [&]<class T>() {
    const T l = static_cast<T>(lo), h = static_cast<T>(hi);
    unary_map<T, T>(y, x, [l, h](T v) { return v < l ? l : (v > h ? h : v); });
  });
  autograd::record<MaskBackward>(y, {x}, [&](MaskBackward& n) {
    Tensor m = empty(x.shape(), DType::b8);
    visit_float(x.dtype(), "clamp",
                [&]<class T>() { unary_map<bool, T>(m, x, [lo, hi](T v) { return v >= lo && v <= hi; }); });
    n.mask = m;
  });
  return y;
}

// ---- where ----

namespace {
struct WhereBackward final : autograd::Node {
  Tensor cond;
  std::vector<Tensor> apply(const Tensor& g) override {
    Tensor z = zeros({}, g.dtype());
    return {Tensor(), needs_grad(1) ? where(cond, g, z) : Tensor(),
            needs_grad(2) ? where(cond, z, g) : Tensor()};
  }
  void release_saved() override { cond = Tensor(); }
  const char* name() const override { return "WhereBackward"; }
};
}  // namespace

Tensor where(const Tensor& cond, const Tensor& a, const Tensor& b) {
  KG_CHECK(cond.dtype() == DType::b8, "where: condition must be a bool tensor, got ",
           dtype_name(cond.dtype()));
  check_same_dtype(a, b, "where");
  const Shape shape = broadcast_shapes(cond.shape(), broadcast_shapes(a.shape(), b.shape()));
  Tensor out = empty(shape, a.dtype());
  const Shape sc = broadcast_strides(cond, shape), sa = broadcast_strides(a, shape),
              sb = broadcast_strides(b, shape);
  StridedLoop<4> loop(shape, {&out.strides(), &sc, &sa, &sb});
  visit_dtype(a.dtype(), [&]<class T>() {
    T* po = out.data<T>();
    const bool* pc = cond.data<bool>();
    const T* pa = a.data<T>();
    const T* pb = b.data<T>();
    loop.run([&](const std::array<int64_t, 4>& off, const std::array<int64_t, 4>& st, int64_t len) {
      for (int64_t i = 0; i < len; ++i)
        po[off[0] + i * st[0]] = pc[off[1] + i * st[1]] ? pa[off[2] + i * st[2]] : pb[off[3] + i * st[3]];
    });
  });
  autograd::record<WhereBackward>(out, {cond, a, b}, [&](WhereBackward& n) { n.cond = cond; });
  return out;
}

// ---- comparisons ----

namespace {
template <class F>
Tensor compare(const Tensor& a, const Tensor& b, F f, const char* name) {
  check_same_dtype(a, b, name);
  Tensor out = empty(broadcast_shapes(a.shape(), b.shape()), DType::b8);
  visit_dtype(a.dtype(),
              [&]<class T>() { binary_map<bool, T, T>(out, a, b, [&](T x, T y) { return f(x, y); }); });
  return out;
}
}  // namespace

Tensor gt(const Tensor& a, const Tensor& b) {
  return compare(
      a, b, [](auto x, auto y) { return x > y; }, "gt");
}
Tensor ge(const Tensor& a, const Tensor& b) {
  return compare(
      a, b, [](auto x, auto y) { return x >= y; }, "ge");
}
Tensor lt(const Tensor& a, const Tensor& b) {
  return compare(
      a, b, [](auto x, auto y) { return x < y; }, "lt");
}
Tensor le(const Tensor& a, const Tensor& b) {
  return compare(
      a, b, [](auto x, auto y) { return x <= y; }, "le");
}
Tensor eq(const Tensor& a, const Tensor& b) {
  return compare(
      a, b, [](auto x, auto y) { return x == y; }, "eq");
}
Tensor ne(const Tensor& a, const Tensor& b) {
  return compare(
      a, b, [](auto x, auto y) { return x != y; }, "ne");
}
Tensor gt(const Tensor& a, double s) { return gt(a, scalar_tensor(s, a.dtype())); }
Tensor lt(const Tensor& a, double s) { return lt(a, scalar_tensor(s, a.dtype())); }
Tensor eq(const Tensor& a, double s) { return eq(a, scalar_tensor(s, a.dtype())); }
Tensor logical_and(const Tensor& a, const Tensor& b) {
  KG_CHECK(a.dtype() == DType::b8 && b.dtype() == DType::b8, "logical_and: expected bool tensors");
  return compare(
      a, b, [](auto x, auto y) { return x && y; }, "logical_and");
}
Tensor logical_not(const Tensor& a) {
  KG_CHECK(a.dtype() == DType::b8, "logical_not: expected a bool tensor, got ", dtype_name(a.dtype()));
  Tensor out = empty(a.shape(), DType::b8);
  unary_map<bool, bool>(out, a, [](bool v) { return !v; });
  return out;
}
Tensor isfinite(const Tensor& x) {
  Tensor out = empty(x.shape(), DType::b8);
  visit_float(x.dtype(), "isfinite",
              [&]<class T>() { unary_map<bool, T>(out, x, [](T v) { return std::isfinite(v); }); });
  return out;
}

// ---- in place ----

namespace {
void check_inplace(const Tensor& a, const char* name) {
  KG_CHECK(!(GradMode::is_enabled() && a.requires_grad()), name,
           ": in-place update of a tensor that requires grad while grad mode is on (use NoGradGuard)");
}
}  // namespace

void add_(const Tensor& a, const Tensor& b) {
  check_inplace(a, "add_");
  check_same_dtype(a, b, "add_");
  KG_CHECK(broadcastable_to(b.shape(), a.shape()), "add_: shape ", shape_str(b.shape()),
           " does not broadcast to ", shape_str(a.shape()));
  if (a.dtype() == DType::f32 && a.shape() == b.shape() && a.is_contiguous() && b.is_contiguous()) {
    float* o = a.data<float>();
    const float* y = b.data<float>();
    BinaryFn fn = kernels().add;
    run_elementwise(a.numel(), [&](int64_t s, int64_t e) { fn(o + s, o + s, y + s, e - s); });
    return;
  }
  visit_dtype(a.dtype(), [&]<class T>() {
    if constexpr (!std::is_same_v<T, bool>) binary_map<T, T, T>(a, a, b, [](T x, T y) { return x + y; });
  });
}

void add_scaled_(const Tensor& a, const Tensor& b, double s) {
  check_inplace(a, "add_scaled_");
  check_same_dtype(a, b, "add_scaled_");
  KG_CHECK(a.shape() == b.shape(), "add_scaled_: shapes differ: ", shape_str(a.shape()), " vs ",
           shape_str(b.shape()));
  if (a.dtype() == DType::f32 && a.is_contiguous() && b.is_contiguous()) {
    float* o = a.data<float>();
    const float* y = b.data<float>();
    ScalarFn fn = kernels().axpy;
    const float sf = static_cast<float>(s);
    run_elementwise(a.numel(), [&](int64_t st, int64_t e) { fn(o + st, y + st, sf, e - st); });
    return;
  }
  visit_float(a.dtype(), "add_scaled_", [&]<class T>() {
    const T st = static_cast<T>(s);
    binary_map<T, T, T>(a, a, b, [st](T x, T y) { return x + st * y; });
  });
}

void mul_(const Tensor& a, double s) {
  check_inplace(a, "mul_");
  visit_dtype(a.dtype(), [&]<class T>() {
    if constexpr (!std::is_same_v<T, bool>) {
      const T st = static_cast<T>(s);
      unary_map<T, T>(a, a, [st](T v) { return static_cast<T>(v * st); });
    }
  });
}

void mul_(const Tensor& a, const Tensor& b) {
  check_inplace(a, "mul_");
  check_same_dtype(a, b, "mul_");
  KG_CHECK(broadcastable_to(b.shape(), a.shape()), "mul_: shape ", shape_str(b.shape()),
           " does not broadcast to ", shape_str(a.shape()));
  visit_dtype(a.dtype(), [&]<class T>() {
    if constexpr (!std::is_same_v<T, bool>) binary_map<T, T, T>(a, a, b, [](T x, T y) { return x * y; });
  });
}

void fill_(const Tensor& a, double v) {
  check_inplace(a, "fill_");
  visit_dtype(a.dtype(), [&]<class T>() {
    const T tv = static_cast<T>(v);
    unary_map<T, T>(a, a, [tv](T) { return tv; });
  });
}

void copy_(const Tensor& a, const Tensor& b) {
  check_inplace(a, "copy_");
  if (b.shape() == a.shape()) {
    copy_into(a, b);
    return;
  }
  KG_CHECK(broadcastable_to(b.shape(), a.shape()), "copy_: shape ", shape_str(b.shape()),
           " does not broadcast to ", shape_str(a.shape()));
  copy_into(a, b.detach().expand(a.shape()));
}

}  // namespace kg

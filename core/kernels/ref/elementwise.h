// Scalar reference elementwise kernels and reductions, templates over float/double. They are the
// specification: the f32 instantiations fill the scalar kernel table, the f64 ones are called directly by
// the ops for double tensors (gradcheck), and every SIMD variant is tested against them.
//
// Semantics pinned here (SIMD variants match them):
// - maximum/minimum propagate NaN (a NaN in either input gives NaN); on ties (+0 vs -0) the first input wins.
// - relu(x) = (0 > x) ? 0 : x, so relu(NaN) = NaN and relu(-0) = -0.
// - relu_backward(gx, y, gy) = y > 0 ? gy : 0 (the subgradient at 0 is 0).
// - sum is blocked (kRefSumBlock elements summed left to right, block sums summed left to right) to keep the
//   error of long vectors low; max/min of an empty range are -inf/+inf, and NaN propagates.
// Header-only templates: nothing here may be included by a file compiled with ISA flags except for the
// `static`-free helpers that are templates (instantiated per translation unit but identical code), which is
// why the ISA files do not include this header at all: they carry their own scalar tails.
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>

namespace kg::ref {

template <class T>
void add_ref(T* y, const T* a, const T* b, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = a[i] + b[i];
}
template <class T>
void sub_ref(T* y, const T* a, const T* b, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = a[i] - b[i];
}
template <class T>
void mul_ref(T* y, const T* a, const T* b, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = a[i] * b[i];
}
template <class T>
void div_ref(T* y, const T* a, const T* b, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = a[i] / b[i];
}

template <class T>
inline T max_scalar_ref(T a, T b) {
  if (a != a) return a;
  if (b != b) return b;
  return b > a ? b : a;
}
template <class T>
inline T min_scalar_ref(T a, T b) {
  if (a != a) return a;
  if (b != b) return b;
  return b < a ? b : a;
}
template <class T>
void maximum_ref(T* y, const T* a, const T* b, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = max_scalar_ref(a[i], b[i]);
}
template <class T>
void minimum_ref(T* y, const T* a, const T* b, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = min_scalar_ref(a[i], b[i]);
}

template <class T>
void add_scalar_ref(T* y, const T* a, T s, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = a[i] + s;
}
template <class T>
void mul_scalar_ref(T* y, const T* a, T s, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = a[i] * s;
}
/// y += s * a (y must not alias a).
template <class T>
void axpy_ref(T* y, const T* a, T s, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] += s * a[i];
}

template <class T>
void neg_ref(T* y, const T* x, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = -x[i];
}
template <class T>
void exp_ref(T* y, const T* x, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = std::exp(x[i]);
}
template <class T>
void log_ref(T* y, const T* x, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = std::log(x[i]);
}
template <class T>
void sqrt_ref(T* y, const T* x, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = std::sqrt(x[i]);
}
template <class T>
void abs_ref(T* y, const T* x, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = std::fabs(x[i]);
}
template <class T>
void relu_ref(T* y, const T* x, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = T(0) > x[i] ? T(0) : x[i];
}

template <class T>
inline T sigmoid_scalar_ref(T x) {
  // exp of the non-positive side only, so large |x| neither overflows nor loses the small tail.
  if (x >= T(0)) return T(1) / (T(1) + std::exp(-x));
  const T e = std::exp(x);
  return e / (T(1) + e);
}
template <class T>
void sigmoid_ref(T* y, const T* x, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = sigmoid_scalar_ref(x[i]);
}
template <class T>
void tanh_ref(T* y, const T* x, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = std::tanh(x[i]);
}

/// softplus(x) = log(1 + e^x), computed without overflow.
template <class T>
inline T softplus_scalar_ref(T x) {
  return x > T(0) ? x + std::log1p(std::exp(-x)) : std::log1p(std::exp(x));
}
/// mish(x) = x * tanh(softplus(x)).
template <class T>
inline T mish_scalar_ref(T x) {
  return x * std::tanh(softplus_scalar_ref(x));
}
template <class T>
void mish_ref(T* y, const T* x, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = mish_scalar_ref(x[i]);
}

/// gx = gy * (y > 0), with y the saved relu output.
template <class T>
void leaky_relu_ref(T* y, const T* x, T s, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = x[i] > T(0) ? x[i] : s * x[i];
}
/// gx = gy where x > 0, s * gy elsewhere, with x the saved input.
template <class T>
void leaky_relu_backward_ref(T* gx, const T* x, const T* gy, T s, int64_t n) {
  for (int64_t i = 0; i < n; ++i) gx[i] = x[i] > T(0) ? gy[i] : s * gy[i];
}
template <class T>
void relu_backward_ref(T* gx, const T* y, const T* gy, int64_t n) {
  for (int64_t i = 0; i < n; ++i) gx[i] = y[i] > T(0) ? gy[i] : T(0);
}
/// gx = gy * y * (1 - y), with y the saved sigmoid output.
template <class T>
void sigmoid_backward_ref(T* gx, const T* y, const T* gy, int64_t n) {
  for (int64_t i = 0; i < n; ++i) gx[i] = gy[i] * (y[i] * (T(1) - y[i]));
}
/// gx = gy * (1 - y^2), with y the saved tanh output.
template <class T>
void tanh_backward_ref(T* gx, const T* y, const T* gy, int64_t n) {
  for (int64_t i = 0; i < n; ++i) gx[i] = gy[i] * (T(1) - y[i] * y[i]);
}
/// mish'(x) = tanh(sp) + x * sigmoid(x) * (1 - tanh(sp)^2), sp = softplus(x); x is the saved input.
template <class T>
inline T mish_grad_scalar_ref(T x) {
  const T t = std::tanh(softplus_scalar_ref(x));
  return t + x * sigmoid_scalar_ref(x) * (T(1) - t * t);
}
template <class T>
void mish_backward_ref(T* gx, const T* x, const T* gy, int64_t n) {
  for (int64_t i = 0; i < n; ++i) gx[i] = gy[i] * mish_grad_scalar_ref(x[i]);
}

inline constexpr int64_t kRefSumBlock = 256;
template <class T>
T sum_ref(const T* x, int64_t n) {
  T total = 0;
  for (int64_t b = 0; b < n; b += kRefSumBlock) {
    const int64_t e = b + kRefSumBlock < n ? b + kRefSumBlock : n;
    T block = 0;
    for (int64_t i = b; i < e; ++i) block += x[i];
    total += block;
  }
  return total;
}
template <class T>
T max_ref(const T* x, int64_t n) {
  T m = -std::numeric_limits<T>::infinity();
  for (int64_t i = 0; i < n; ++i) m = max_scalar_ref(m, x[i]);
  return m;
}
template <class T>
T min_ref(const T* x, int64_t n) {
  T m = std::numeric_limits<T>::infinity();
  for (int64_t i = 0; i < n; ++i) m = min_scalar_ref(m, x[i]);
  return m;
}

/// Softmax / log_softmax of each of `rows` contiguous rows of length d (max-shifted; NaN anywhere in a row
/// gives a NaN row).
template <class T>
void softmax_rows_ref(T* y, const T* x, int64_t rows, int64_t d, bool log) {
  for (int64_t r = 0; r < rows; ++r) {
    const T* xr = x + r * d;
    T* yr = y + r * d;
    const T m = max_ref(xr, d);  // NaN if the row has one
    T s = 0;
    for (int64_t i = 0; i < d; ++i) s += std::exp(xr[i] - m);
    if (log) {
      const T ls = std::log(s);
      for (int64_t i = 0; i < d; ++i) yr[i] = (xr[i] - m) - ls;
    } else {
      const T inv = T(1) / s;
      for (int64_t i = 0; i < d; ++i) yr[i] = std::exp(xr[i] - m) * inv;
    }
  }
}
/// Backward of softmax_rows_ref from its output y (gx may alias g).
template <class T>
void softmax_rows_backward_ref(T* gx, const T* y, const T* g, int64_t rows, int64_t d, bool log) {
  for (int64_t r = 0; r < rows; ++r) {
    const T* yr = y + r * d;
    const T* gr = g + r * d;
    T* o = gx + r * d;
    T s = 0;
    for (int64_t i = 0; i < d; ++i) s += log ? gr[i] : gr[i] * yr[i];
    for (int64_t i = 0; i < d; ++i) o[i] = log ? gr[i] - std::exp(yr[i]) * s : (gr[i] - s) * yr[i];
  }
}

/// The k-smallest row scan of KernelTable::topk_scan (sorted insertion).
template <class T>
int64_t topk_scan_ref(T* ld, int32_t* lj, int64_t cnt, int64_t want, const T* d, int64_t n, int64_t j0,
                      int64_t skip) {
  if (want < 1) return cnt;
  T worst = cnt < want ? std::numeric_limits<T>::infinity() : ld[want - 1];
  for (int64_t q = 0; q < n; ++q) {
    const T v = d[q];
    if (!(v < worst) || j0 + q == skip) continue;
    int64_t p = cnt < want ? cnt++ : want - 1;
    while (p > 0 && ld[p - 1] > v) {
      ld[p] = ld[p - 1];
      lj[p] = lj[p - 1];
      --p;
    }
    ld[p] = v;
    lj[p] = static_cast<int32_t>(j0 + q);
    if (cnt == want) worst = ld[want - 1];
  }
  return cnt;
}

}  // namespace kg::ref

// Scalar reference normalisation row kernels (the specification of the kernel table's norm_* entries),
// templates over float/double: the f32 instantiations fill the scalar table, the f64 ones are called by the
// ops for double tensors. Every term is formed and added in double, left to right; affine and combine round
// once per operation in T, as written. Not included by the ISA files (see ref/elementwise.h).
#pragma once

#include <cstdint>

#include "core/kernels/kernels.h"

namespace kg::ref {

/// {sum(x - shift), sum((x - shift)^2)}, each x - shift taken in double.
template <class T>
NormSums norm_stats_ref(const T* x, T shift, int64_t n) {
  double s1 = 0, s2 = 0;
  for (int64_t i = 0; i < n; ++i) {
    const double d = static_cast<double>(x[i]) - static_cast<double>(shift);
    s1 += d;
    s2 += d * d;
  }
  return {s1, s2};
}

/// {sum(gy), sum(gy * (x - m))}, in double.
template <class T>
NormSums norm_grad_stats_ref(const T* x, const T* gy, T m, int64_t n) {
  double sg = 0, sgx = 0;
  for (int64_t i = 0; i < n; ++i) {
    const double g = gy[i];
    sg += g;
    sgx += g * (static_cast<double>(x[i]) - static_cast<double>(m));
  }
  return {sg, sgx};
}

/// y = a * (x - m) + c.
template <class T>
void norm_affine_ref(T* y, const T* x, T m, T a, T c, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = a * (x[i] - m) + c;
}

/// dx = k1 * gy + k2 * (x - m) + k3.
template <class T>
void norm_combine_ref(T* dx, const T* x, const T* gy, T m, T k1, T k2, T k3, int64_t n) {
  for (int64_t i = 0; i < n; ++i) dx[i] = k1 * gy[i] + k2 * (x[i] - m) + k3;
}

}  // namespace kg::ref

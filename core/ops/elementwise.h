// Elementwise ops with NumPy broadcasting: arithmetic, unary math, comparisons, where, in-place updates.
// All differentiable ops here accept any strides and return a new contiguous tensor. Both operands of a
// binary op must have the same dtype (a double scalar takes the tensor's dtype).
#pragma once

#include "core/tensor.h"

namespace kg {

/// a + b, a - b, a * b, a / b: broadcast to broadcast_shapes(a, b). Backward saves a and/or b as needed
/// (add/sub save nothing; mul saves both; div saves b and the output).
Tensor add(const Tensor& a, const Tensor& b);
Tensor sub(const Tensor& a, const Tensor& b);
Tensor mul(const Tensor& a, const Tensor& b);
Tensor div(const Tensor& a, const Tensor& b);
/// Elementwise max/min; the gradient goes to a where a >= b (resp. a <= b), else to b.
Tensor maximum(const Tensor& a, const Tensor& b);
Tensor minimum(const Tensor& a, const Tensor& b);

Tensor add(const Tensor& a, double s);
Tensor sub(const Tensor& a, double s);
Tensor mul(const Tensor& a, double s);
Tensor div(const Tensor& a, double s);
/// s - a.
Tensor rsub(double s, const Tensor& a);

Tensor neg(const Tensor& x);
Tensor exp(const Tensor& x);   // saves the output
Tensor log(const Tensor& x);   // saves the input
Tensor sqrt(const Tensor& x);  // saves the output
/// |x|; subgradient 0 at x == 0.
Tensor abs(const Tensor& x);
/// x^p for a scalar exponent; saves x.
Tensor pow(const Tensor& x, double p);
Tensor square(const Tensor& x);
/// min(max(x, lo), hi); pass -inf / inf for a one-sided clamp. Gradient passes where lo <= x <= hi.
Tensor clamp(const Tensor& x, double lo, double hi);
/// sign(x) in {-1, 0, 1}; not differentiable (zero gradient).
Tensor sign(const Tensor& x);

/// cond ? a : b, broadcasting all three; cond is a bool (b8) tensor. Differentiable in a and b.
Tensor where(const Tensor& cond, const Tensor& a, const Tensor& b);

/// Comparisons (broadcasting), returning b8 tensors; not differentiable.
Tensor gt(const Tensor& a, const Tensor& b);
Tensor ge(const Tensor& a, const Tensor& b);
Tensor lt(const Tensor& a, const Tensor& b);
Tensor le(const Tensor& a, const Tensor& b);
Tensor eq(const Tensor& a, const Tensor& b);
Tensor ne(const Tensor& a, const Tensor& b);
Tensor gt(const Tensor& a, double s);
Tensor lt(const Tensor& a, double s);
Tensor eq(const Tensor& a, double s);
/// Logical ops on b8 tensors.
Tensor logical_and(const Tensor& a, const Tensor& b);
Tensor logical_not(const Tensor& a);
/// True where x is NaN or +-inf.
Tensor isfinite(const Tensor& x);

// ---- in place (never recorded: for optimisers, gradient accumulation, initialisation) ----
// They throw when `a` requires grad and grad mode is on (that would corrupt the graph).
/// a += b (b broadcast to a's shape).
void add_(const Tensor& a, const Tensor& b);
/// a += s * b (axpy; b must have a's shape).
void add_scaled_(const Tensor& a, const Tensor& b, double s);
void mul_(const Tensor& a, double s);
void mul_(const Tensor& a, const Tensor& b);
void fill_(const Tensor& a, double v);
inline void zero_(const Tensor& a) { fill_(a, 0.0); }
/// a = b (b broadcast to a's shape, converting dtype).
void copy_(const Tensor& a, const Tensor& b);

// ---- operators ----
inline Tensor operator+(const Tensor& a, const Tensor& b) { return add(a, b); }
inline Tensor operator-(const Tensor& a, const Tensor& b) { return sub(a, b); }
inline Tensor operator*(const Tensor& a, const Tensor& b) { return mul(a, b); }
inline Tensor operator/(const Tensor& a, const Tensor& b) { return div(a, b); }
inline Tensor operator+(const Tensor& a, double s) { return add(a, s); }
inline Tensor operator-(const Tensor& a, double s) { return sub(a, s); }
inline Tensor operator*(const Tensor& a, double s) { return mul(a, s); }
inline Tensor operator/(const Tensor& a, double s) { return div(a, s); }
inline Tensor operator+(double s, const Tensor& a) { return add(a, s); }
inline Tensor operator-(double s, const Tensor& a) { return rsub(s, a); }
inline Tensor operator*(double s, const Tensor& a) { return mul(a, s); }
inline Tensor operator-(const Tensor& a) { return neg(a); }

}  // namespace kg

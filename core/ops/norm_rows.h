// Internal to core/ops (norm.cpp, sync_norm.cpp; not part of the public API): the per-row passes of
// batch_norm and sync_batch_norm over contiguous runs of a (B, C, S) view, and the per-channel arithmetic
// both ops share (argument checks, running-stat update, forward and backward coefficients). The row passes
// are one sweep each: f32 through the kernel table's fused norm_* kernels (SIMD on every ISA, no ISA flags
// here), f64 and very short f32 runs through the ref/norm.h loops.
#pragma once

#include <algorithm>
#include <cstdint>
#include <type_traits>
#include <vector>

#include "core/check.h"
#include "core/kernels/kernels.h"
#include "core/kernels/ref/norm.h"
#include "core/parallel.h"
#include "core/tensor.h"

namespace kg::norm_detail {

/// f32 runs shorter than this use the ref loops: for a handful of values the indirect call and the masked
/// tail cost more than the vector body saves ((B, C) inputs have runs of 1).
inline constexpr int64_t kShortRun = 16;

/// x viewed as (B, C, S), S the product of x's trailing dims.
struct BnDims {
  int64_t B = 1, C = 1, S = 1;
  int64_t n() const { return B * S; }  // values per channel
  int64_t row(int64_t b, int64_t c) const { return (b * C + c) * S; }
};

/// Channels per parallel chunk: small tensors stay on one thread (waking threads costs more than the work).
inline int64_t channel_grain(const BnDims& d) {
  return std::max<int64_t>(1, 32768 / std::max<int64_t>(d.n(), 1));
}

/// What both batch-norm backward nodes save (BatchNormBackward, SyncBatchNormBackward derive from it).
struct BnSaved {
  Tensor x;                    // contiguous (B, C, S) data of the input
  Tensor weight;               // (C) or undefined
  Tensor mean, rstd;           // (C), x's dtype: the mean rounded to x's dtype and 1/sqrt(var + eps)
  std::vector<double> mean64;  // (C) the mean before rounding (batch statistics only)
  BnDims d;
  Shape x_shape;

  /// {gx (x's shape), gw (C), gb (C)} of dtype dt, each allocated only when needed (undefined otherwise).
  std::vector<Tensor> alloc_grads(bool need_x, bool need_w, bool need_b, DType dt) const {
    return {need_x ? empty(x_shape, dt) : Tensor(), need_w ? empty({d.C}, dt) : Tensor(),
            need_b ? empty({d.C}, dt) : Tensor()};
  }
  void release_tensors() { x = weight = mean = rstd = Tensor(); }
};

/// f(c) for every channel, in parallel over channels.
template <class F>
void for_channels(const BnDims& d, F&& f) {
  parallel_for(0, d.C, channel_grain(d), [&](int64_t c0, int64_t c1) {
    for (int64_t c = c0; c < c1; ++c) f(c);
  });
}

inline void add_to(NormSums& acc, const NormSums& s) {
  acc.s1 += s.s1;
  acc.s2 += s.s2;
}

/// {sum(x - shift), sum((x - shift)^2)} over x[0, n), in double.
template <class T>
NormSums row_stats(const T* x, T shift, int64_t n) {
  if constexpr (std::is_same_v<T, float>) {
    if (n >= kShortRun) return kernels().norm_stats(x, shift, n);
  }
  return ref::norm_stats_ref(x, shift, n);
}

/// {sum(gy), sum(gy * (x - m))} over [0, n), in double.
template <class T>
NormSums row_grad_stats(const T* x, const T* gy, T m, int64_t n) {
  if constexpr (std::is_same_v<T, float>) {
    if (n >= kShortRun) return kernels().norm_grad_stats(x, gy, m, n);
  }
  return ref::norm_grad_stats_ref(x, gy, m, n);
}

/// y = a * (x - m) + c over [0, n).
template <class T>
void row_affine(T* y, const T* x, T m, T a, T c, int64_t n) {
  if constexpr (std::is_same_v<T, float>) {
    if (n >= kShortRun) return kernels().norm_affine(y, x, m, a, c, n);
  }
  ref::norm_affine_ref(y, x, m, a, c, n);
}

/// dx = k1 * gy + k2 * (x - m) + k3 over [0, n).
template <class T>
void row_combine(T* dx, const T* x, const T* gy, T m, T k1, T k2, T k3, int64_t n) {
  if constexpr (std::is_same_v<T, float>) {
    if (n >= kShortRun) return kernels().norm_combine(dx, x, gy, m, k1, k2, k3, n);
  }
  ref::norm_combine_ref(dx, x, gy, m, k1, k2, k3, n);
}

/// A (C) tensor argument (weight, bias, running stats): undefined, or (C) of x's dtype. `op` names the
/// caller.
inline void check_channel_tensor(const Tensor& t, const Tensor& x, int64_t C, const char* what,
                                 const char* op) {
  if (!t.defined()) return;
  KG_CHECK(t.dim() == 1 && t.size(0) == C, op, ": ", what, " must be (", C, ") for x ", shape_str(x.shape()),
           ", got ", shape_str(t.shape()));
  KG_CHECK(t.dtype() == x.dtype(), op, ": ", what, " dtype ", dtype_name(t.dtype()), " differs from x's ",
           dtype_name(x.dtype()));
}

/// The argument checks batch_norm and sync_batch_norm share: x (B, C, ...) f32/f64; weight, bias and the
/// running stats (C) tensors of x's dtype or undefined; running stats both or neither, not requiring grad;
/// eps >= 0. Throws kg::Error naming `op`, the argument and the shapes.
inline void check_bn_args(const char* op, const Tensor& x, const Tensor& weight, const Tensor& bias,
                          const Tensor& running_mean, const Tensor& running_var, double eps) {
  KG_CHECK(x.dim() >= 2, op, ": expected x (B, C, ...), got ", shape_str(x.shape()));
  KG_CHECK(x.dtype() == DType::f32 || x.dtype() == DType::f64, op, ": expected f32 or f64 x, got ",
           dtype_name(x.dtype()));
  const int64_t C = x.size(1);
  check_channel_tensor(weight, x, C, "weight", op);
  check_channel_tensor(bias, x, C, "bias", op);
  check_channel_tensor(running_mean, x, C, "running_mean", op);
  check_channel_tensor(running_var, x, C, "running_var", op);
  KG_CHECK(running_mean.defined() == running_var.defined(), op,
           ": give both running_mean and running_var, or neither");
  KG_CHECK(!running_mean.defined() || (!running_mean.requires_grad() && !running_var.requires_grad()), op,
           ": running stats must not require grad (they are buffers updated in place)");
  KG_CHECK(eps >= 0, op, ": eps must be >= 0, got ", eps);
}

/// running = (1 - momentum) running + momentum batch, with the UNBIASED variance (n values per channel).
template <class T>
void update_running_stats(T* rm, T* rv, double momentum, double mean, double var, double n) {
  *rm = static_cast<T>((1.0 - momentum) * *rm + momentum * mean);
  *rv = static_cast<T>((1.0 - momentum) * *rv + momentum * var * n / (n - 1.0));
}

/// Forward coefficients of one channel: y = scale (x - centre) + shift.
template <class T>
struct BnAffine {
  T centre, scale, shift;
};

/// For y = w r (x - m) + b (r = 1/sqrt(var + eps)): centre = m rounded to T, and the rounding m - centre
/// folded into shift in double, so that nothing cancels between w r x and w r m when |m| is large against the
/// spread.
template <class T>
BnAffine<T> bn_affine_coeffs(double m, double r, double w, double b) {
  const T centre = static_cast<T>(m);
  const double sc = w * r;
  return {centre, static_cast<T>(sc), static_cast<T>(b + sc * (static_cast<double>(centre) - m))};
}

/// Backward coefficients of one channel: dx = k1 gy + k2 (x - centre) + k3.
template <class T>
struct BnDx {
  T k1, k2, k3;
};

/// With batch statistics, dx = w r (gy - sum(gy)/n - xhat sum(gy xhat)/n), xhat = (x - m) r; otherwise (eval)
/// dx = w r gy. sg = sum(gy) and sgxc = sum(gy (x - m)) are over the n values (all processes for sync), and
/// dm = centre - m is the rounding of the centre the rows are taken about (see centred_sgx). Centring on the
/// rounded mean and correcting in double keeps dx free of the cancellation k2 x + k3 has when |m| is large.
template <class T>
BnDx<T> bn_dx_coeffs(double w, double r, double sg, double sgxc, double dm, double n, bool batch_stats) {
  const double a = w * r;
  const double k2 = batch_stats ? -w * r * r * r * sgxc / n : 0.0;
  const double k3 = batch_stats ? -a * sg / n + k2 * dm : 0.0;
  return {static_cast<T>(a), static_cast<T>(k2), static_cast<T>(k3)};
}

/// sum(gy (x - m)) from s = {sum(gy), sum(gy (x - centre))} and dm = centre - m.
inline double centred_sgx(const NormSums& s, double dm) { return s.s2 + dm * s.s1; }

}  // namespace kg::norm_detail

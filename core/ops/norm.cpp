// batch_norm and layer_norm. batch_norm views x as (B, C, S) and works per channel (parallel over C); the
// f32 inner loops run on L1-sized chunks through the kernel table (SIMD on every ISA without ISA flags here),
// f64 uses plain loops. Statistics accumulate in double, shifted by the channel's first value so that the
// one-pass variance does not cancel for data with a large mean.
#include "core/ops/norm.h"

#include <cmath>

#include "core/autograd/node.h"
#include "core/kernels/kernels.h"
#include "core/ops.h"
#include "core/ops/dispatch.h"
#include "core/parallel.h"

namespace kg {
namespace {

constexpr int64_t kChunk = 2048;  // floats per L1-resident chunk

constexpr int64_t kShortRun = 32;  // float runs shorter than this use the plain loops (no call overhead)
constexpr int64_t kLongRow = 512;  // rows at least this long are processed channel by channel

/// Plain loops over contiguous runs (the double path, and float runs too short for the kernel table).
template <class T>
struct ScalarRowOps {
  // s1 += sum(x - shift), s2 += sum((x - shift)^2)
  static void stats(const T* x, int64_t n, T shift, double& s1, double& s2) {
    for (int64_t i = 0; i < n; ++i) {
      const double d = static_cast<double>(x[i]) - shift;
      s1 += d;
      s2 += d * d;
    }
  }
  // sg += sum(gy), sgx += sum(gy * (x - mean))
  static void grad_stats(const T* x, const T* gy, int64_t n, T mean, double& sg, double& sgx) {
    for (int64_t i = 0; i < n; ++i) {
      sg += gy[i];
      sgx += static_cast<double>(gy[i]) * (x[i] - mean);
    }
  }
  // y = a * (x - m) + c
  static void affine(T* y, const T* x, int64_t n, T m, T a, T c) {
    for (int64_t i = 0; i < n; ++i) y[i] = a * (x[i] - m) + c;
  }
  // dx = k1 * gy + k2 * (x - m) + k3
  static void combine(T* dx, const T* x, const T* gy, int64_t n, T m, T k1, T k2, T k3) {
    for (int64_t i = 0; i < n; ++i) dx[i] = k1 * gy[i] + k2 * (x[i] - m) + k3;
  }
};

template <class T>
struct RowOps : ScalarRowOps<T> {};

/// float: L1-sized chunks through the kernel table (SIMD on every ISA).
template <>
struct RowOps<float> {
  using Plain = ScalarRowOps<float>;
  static void stats(const float* x, int64_t n, float shift, double& s1, double& s2) {
    if (n < kShortRun) return Plain::stats(x, n, shift, s1, s2);
    const KernelTable& k = kernels();
    float tmp[kChunk];
    for (int64_t i = 0; i < n; i += kChunk) {
      const int64_t len = std::min(kChunk, n - i);
      k.add_scalar(tmp, x + i, -shift, len);
      s1 += k.sum(tmp, len);
      k.mul(tmp, tmp, tmp, len);
      s2 += k.sum(tmp, len);
    }
  }
  static void grad_stats(const float* x, const float* gy, int64_t n, float mean, double& sg, double& sgx) {
    if (n < kShortRun) return Plain::grad_stats(x, gy, n, mean, sg, sgx);
    const KernelTable& k = kernels();
    float tmp[kChunk];
    for (int64_t i = 0; i < n; i += kChunk) {
      const int64_t len = std::min(kChunk, n - i);
      sg += k.sum(gy + i, len);
      k.add_scalar(tmp, x + i, -mean, len);
      k.mul(tmp, tmp, gy + i, len);
      sgx += k.sum(tmp, len);
    }
  }
  static void affine(float* y, const float* x, int64_t n, float m, float a, float c) {
    if (n < kShortRun) return Plain::affine(y, x, n, m, a, c);
    const KernelTable& k = kernels();
    for (int64_t i = 0; i < n; i += kChunk) {
      const int64_t len = std::min(kChunk, n - i);
      k.add_scalar(y + i, x + i, -m, len);
      k.mul_scalar(y + i, y + i, a, len);
      k.add_scalar(y + i, y + i, c, len);
    }
  }
  static void combine(float* dx, const float* x, const float* gy, int64_t n, float m, float k1, float k2, float k3) {
    if (n < kShortRun) return Plain::combine(dx, x, gy, n, m, k1, k2, k3);
    const KernelTable& k = kernels();
    for (int64_t i = 0; i < n; i += kChunk) {
      const int64_t len = std::min(kChunk, n - i);
      k.add_scalar(dx + i, x + i, -m, len);
      k.mul_scalar(dx + i, dx + i, k2, len);
      k.axpy(dx + i, gy + i, k1, len);
      k.add_scalar(dx + i, dx + i, k3, len);
    }
  }
};

struct BnDims {
  int64_t B = 1, C = 1, S = 1;
  int64_t n() const { return B * S; }
};

/// Channels per parallel chunk: small tensors stay on one thread (waking threads costs more than the work).
int64_t channel_grain(const BnDims& d) { return std::max<int64_t>(1, 32768 / std::max<int64_t>(d.n(), 1)); }

/// For channels [c0, c1): phase1(b, c) on every row, then finish(c), then phase2(b, c). Long rows go channel
/// by channel, so phase 2 re-reads the channel from L2; short rows ((B, C) or (B, C, small N)) go batch-major,
/// so each phase streams the rows once instead of touching every cache line once per channel.
template <class P1, class Fin, class P2>
void channel_phases(const BnDims& d, int64_t c0, int64_t c1, P1&& phase1, Fin&& finish, P2&& phase2) {
  if (d.S >= kLongRow) {
    for (int64_t c = c0; c < c1; ++c) {
      for (int64_t b = 0; b < d.B; ++b) phase1(b, c);
      finish(c);
      for (int64_t b = 0; b < d.B; ++b) phase2(b, c);
    }
    return;
  }
  for (int64_t b = 0; b < d.B; ++b)
    for (int64_t c = c0; c < c1; ++c) phase1(b, c);
  for (int64_t c = c0; c < c1; ++c) finish(c);
  for (int64_t b = 0; b < d.B; ++b)
    for (int64_t c = c0; c < c1; ++c) phase2(b, c);
}

struct BatchNormBackward final : autograd::Node {
  Tensor x;       // contiguous (B, C, S) data of the input
  Tensor weight;  // (C) or undefined
  Tensor mean, rstd;  // (C), x's dtype
  std::vector<double> mean64;  // (C) the batch mean before rounding to x's dtype (batch statistics only)
  BnDims d;
  bool batch_stats = true;
  Shape x_shape;
  std::vector<Tensor> apply(const Tensor& g_in) override {
    if (released) autograd::throw_released(*this);
    const Tensor gy = g_in.contiguous();
    const bool need_x = needs_grad(0), need_w = needs_grad(1) && weight.defined(), need_b = needs_grad(2);
    Tensor gx = need_x ? empty(x_shape, gy.dtype()) : Tensor();
    Tensor gw = need_w ? empty({d.C}, gy.dtype()) : Tensor();
    Tensor gb = need_b ? empty({d.C}, gy.dtype()) : Tensor();
    const Tensor wc = weight.defined() ? weight.contiguous() : Tensor();
    detail::visit_float(gy.dtype(), "batch_norm backward", [&]<class T>() {
      const T* px = x.data<T>();
      const T* pg = gy.data<T>();
      const T* pm = mean.data<T>();
      const T* pr = rstd.data<T>();
      const T* pw = wc.defined() ? wc.data<T>() : nullptr;
      T* pgx = need_x ? gx.data<T>() : nullptr;
      const bool need_sums = need_w || need_b || batch_stats;
      const double n = static_cast<double>(d.n());
      parallel_for(0, d.C, channel_grain(d), [&](int64_t c0, int64_t c1) {
        const size_t nc = static_cast<size_t>(c1 - c0);
        std::vector<double> sg(nc, 0.0), sgx(nc, 0.0);
        std::vector<T> k1(nc), k2(nc), k3(nc);
        channel_phases(
            d, c0, c1,
            [&](int64_t b, int64_t c) {
              if (!need_sums) return;
              const int64_t o = (b * d.C + c) * d.S;
              RowOps<T>::grad_stats(px + o, pg + o, d.S, pm[c], sg[c - c0], sgx[c - c0]);
            },
            [&](int64_t c) {
              const size_t i = static_cast<size_t>(c - c0);
              // The rows were centred on pm[c], the mean rounded to T; dm = pm[c] - exact mean. Centring on the
              // rounded mean and correcting in double keeps dx free of the cancellation k2 x + k3 had when |mean|
              // is large against the spread (an error of eps |mean| / std relative, amplified again upstream).
              const double dm = batch_stats ? static_cast<double>(pm[c]) - mean64[static_cast<size_t>(c)] : 0.0;
              const double sgxc = sgx[i] + dm * sg[i];  // sum(gy (x - mean))
              if (need_w) gw.data<T>()[c] = static_cast<T>(sgxc * pr[c]);
              if (need_b) gb.data<T>()[c] = static_cast<T>(sg[i]);
              // dx = w r (gy - sum(gy)/n - xhat sum(gy xhat)/n) = k1 gy + k2 (x - pm) + k3 (batch stats);
              // w r gy (eval).
              const double w = pw ? pw[c] : 1.0, r = pr[c];
              const double a = w * r;
              const double bx = batch_stats ? -w * r * r * r * sgxc / n : 0.0;
              const double cst = batch_stats ? -a * sg[i] / n + bx * dm : 0.0;
              k1[i] = static_cast<T>(a);
              k2[i] = static_cast<T>(bx);
              k3[i] = static_cast<T>(cst);
            },
            [&](int64_t b, int64_t c) {
              if (!need_x) return;
              const int64_t o = (b * d.C + c) * d.S;
              const size_t i = static_cast<size_t>(c - c0);
              RowOps<T>::combine(pgx + o, px + o, pg + o, d.S, pm[c], k1[i], k2[i], k3[i]);
            });
      });
    });
    return {gx, gw, gb};
  }
  void release_saved() override { x = weight = mean = rstd = Tensor(); }
  const char* name() const override { return "BatchNormBackward"; }
};

void check_channel_tensor(const Tensor& t, const Tensor& x, int64_t C, const char* what, const char* op) {
  if (!t.defined()) return;
  KG_CHECK(t.dim() == 1 && t.size(0) == C, op, ": ", what, " must be (", C, ") for x ", shape_str(x.shape()),
           ", got ", shape_str(t.shape()));
  KG_CHECK(t.dtype() == x.dtype(), op, ": ", what, " dtype ", dtype_name(t.dtype()), " differs from x's ",
           dtype_name(x.dtype()));
}

}  // namespace

Tensor batch_norm(const Tensor& x, const Tensor& weight, const Tensor& bias, const Tensor& running_mean,
                  const Tensor& running_var, bool training, double momentum, double eps) {
  KG_CHECK(x.dim() >= 2, "batch_norm: expected x (B, C, ...), got ", shape_str(x.shape()));
  KG_CHECK(x.dtype() == DType::f32 || x.dtype() == DType::f64, "batch_norm: expected f32 or f64 x, got ",
           dtype_name(x.dtype()));
  BnDims d;
  d.B = x.size(0);
  d.C = x.size(1);
  d.S = x.numel() / std::max<int64_t>(d.B * d.C, 1);
  check_channel_tensor(weight, x, d.C, "weight", "batch_norm");
  check_channel_tensor(bias, x, d.C, "bias", "batch_norm");
  check_channel_tensor(running_mean, x, d.C, "running_mean", "batch_norm");
  check_channel_tensor(running_var, x, d.C, "running_var", "batch_norm");
  KG_CHECK(running_mean.defined() == running_var.defined(),
           "batch_norm: give both running_mean and running_var, or neither");
  const bool have_running = running_mean.defined();
  KG_CHECK(!have_running || (!running_mean.requires_grad() && !running_var.requires_grad()),
           "batch_norm: running stats must not require grad (they are buffers updated in place)");
  const bool batch_stats = training || !have_running;
  KG_CHECK(!training || d.n() > 1, "batch_norm: expected more than 1 value per channel when training, got x ",
           shape_str(x.shape()));
  KG_CHECK(eps >= 0, "batch_norm: eps must be >= 0, got ", eps);

  const Tensor xc = x.detach().contiguous();
  Tensor y = empty(x.shape(), x.dtype());
  Tensor mean = empty({d.C}, x.dtype()), rstd = empty({d.C}, x.dtype());
  std::vector<double> mean64(static_cast<size_t>(d.C), 0.0);
  detail::visit_float(x.dtype(), "batch_norm", [&]<class T>() {
    const T* px = xc.data<T>();
    T* py = y.data<T>();
    T* pm = mean.data<T>();
    T* pr = rstd.data<T>();
    const Tensor wc = weight.defined() ? weight.detach().contiguous() : Tensor();
    const Tensor bc = bias.defined() ? bias.detach().contiguous() : Tensor();
    const T* pw = wc.defined() ? wc.data<T>() : nullptr;
    const T* pb = bc.defined() ? bc.data<T>() : nullptr;
    T* prm = have_running ? running_mean.data<T>() : nullptr;
    T* prv = have_running ? running_var.data<T>() : nullptr;
    const int64_t srm = have_running ? running_mean.stride(0) : 0, srv = have_running ? running_var.stride(0) : 0;
    const double n = static_cast<double>(d.n());
    parallel_for(0, d.C, channel_grain(d), [&](int64_t c0, int64_t c1) {
      const size_t nc = static_cast<size_t>(c1 - c0);
      std::vector<double> s1(nc, 0.0), s2(nc, 0.0);
      std::vector<T> scale(nc), shift(nc), centre(nc);
      channel_phases(
          d, c0, c1,
          [&](int64_t b, int64_t c) {
            if (!batch_stats) return;
            const size_t i = static_cast<size_t>(c - c0);
            RowOps<T>::stats(px + (b * d.C + c) * d.S, d.S, px[c * d.S], s1[i], s2[i]);
          },
          [&](int64_t c) {
            const size_t i = static_cast<size_t>(c - c0);
            double m, var;
            if (batch_stats) {
              m = px[c * d.S] + s1[i] / n;  // the sums are shifted by the channel's first value
              var = std::max(0.0, (s2[i] - s1[i] * s1[i] / n) / n);
              if (training && have_running) {
                prm[c * srm] = static_cast<T>((1.0 - momentum) * prm[c * srm] + momentum * m);
                prv[c * srv] = static_cast<T>((1.0 - momentum) * prv[c * srv] + momentum * var * n / (n - 1.0));
              }
            } else {
              m = prm[c * srm];
              var = prv[c * srv];
            }
            const double r = 1.0 / std::sqrt(var + eps);
            pm[c] = static_cast<T>(m);
            pr[c] = static_cast<T>(r);
            if (batch_stats) mean64[static_cast<size_t>(c)] = m;
            // y = sc (x - m) + b, computed as sc (x - pm) + (b + sc (pm - m)) with pm = m rounded to T: no
            // cancellation between sc x and sc m when |m| is large against the spread.
            const double sc = (pw ? pw[c] : 1.0) * r;
            centre[i] = pm[c];
            scale[i] = static_cast<T>(sc);
            shift[i] = static_cast<T>((pb ? pb[c] : 0.0) + sc * (static_cast<double>(pm[c]) - m));
          },
          [&](int64_t b, int64_t c) {
            const int64_t o = (b * d.C + c) * d.S;
            const size_t i = static_cast<size_t>(c - c0);
            RowOps<T>::affine(py + o, px + o, d.S, centre[i], scale[i], shift[i]);
          });
    });
  });
  autograd::record<BatchNormBackward>(y, {x, weight, bias}, [&](BatchNormBackward& nd) {
    nd.x = xc;
    nd.weight = weight.defined() ? weight.detach() : Tensor();
    nd.mean = mean;
    nd.rstd = rstd;
    nd.mean64 = std::move(mean64);
    nd.d = d;
    nd.batch_stats = batch_stats;
    nd.x_shape = x.shape();
  });
  return y;
}

// ---- layer_norm ----

namespace {

struct LayerNormBackward final : autograd::Node {
  Tensor x, weight, mean, rstd;  // x contiguous (R, N); weight (N) or undefined; mean, rstd (R)
  int64_t R = 0, N = 0;
  Shape x_shape, w_shape;
  std::vector<Tensor> apply(const Tensor& g_in) override {
    if (released) autograd::throw_released(*this);
    const Tensor gy = g_in.contiguous();
    std::vector<Tensor> out(3);
    detail::visit_float(gy.dtype(), "layer_norm backward", [&]<class T>() {
      const T* px = x.data<T>();
      const T* pg = gy.data<T>();
      const T* pm = mean.data<T>();
      const T* pr = rstd.data<T>();
      const T* pw = weight.defined() ? weight.data<T>() : nullptr;
      if (needs_grad(0)) {
        Tensor gx = empty(x_shape, gy.dtype());
        T* pgx = gx.data<T>();
        parallel_for(0, R, std::max<int64_t>(1, 4096 / std::max<int64_t>(N, 1)), [&](int64_t r0, int64_t r1) {
          for (int64_t r = r0; r < r1; ++r) {
            const T* xr = px + r * N;
            const T* gr = pg + r * N;
            double a = 0, bsum = 0;
            for (int64_t j = 0; j < N; ++j) {
              const double gh = static_cast<double>(gr[j]) * (pw ? pw[j] : 1.0);
              a += gh;
              bsum += gh * (xr[j] - pm[r]) * pr[r];
            }
            a /= static_cast<double>(N);
            bsum /= static_cast<double>(N);
            for (int64_t j = 0; j < N; ++j) {
              const double gh = static_cast<double>(gr[j]) * (pw ? pw[j] : 1.0);
              const double xh = (xr[j] - pm[r]) * static_cast<double>(pr[r]);
              pgx[r * N + j] = static_cast<T>(pr[r] * (gh - a - xh * bsum));
            }
          }
        });
        out[0] = gx;
      }
      if ((needs_grad(1) && weight.defined()) || needs_grad(2)) {
        Tensor gw = empty(w_shape, gy.dtype()), gb = empty(w_shape, gy.dtype());
        T* pgw = gw.data<T>();
        T* pgb = gb.data<T>();
        parallel_for(0, N, 64, [&](int64_t j0, int64_t j1) {
          for (int64_t j = j0; j < j1; ++j) {
            double sw = 0, sb = 0;
            for (int64_t r = 0; r < R; ++r) {
              const double g = pg[r * N + j];
              sw += g * (px[r * N + j] - pm[r]) * pr[r];
              sb += g;
            }
            pgw[j] = static_cast<T>(sw);
            pgb[j] = static_cast<T>(sb);
          }
        });
        if (needs_grad(1) && weight.defined()) out[1] = gw;
        if (needs_grad(2)) out[2] = gb;
      }
    });
    return out;
  }
  void release_saved() override { x = weight = mean = rstd = Tensor(); }
  const char* name() const override { return "LayerNormBackward"; }
};

}  // namespace

Tensor layer_norm(const Tensor& x, int64_t normalized_ndim, const Tensor& weight, const Tensor& bias, double eps) {
  KG_CHECK(x.dtype() == DType::f32 || x.dtype() == DType::f64, "layer_norm: expected f32 or f64 x, got ",
           dtype_name(x.dtype()));
  KG_CHECK(normalized_ndim >= 1 && normalized_ndim <= x.dim(), "layer_norm: normalized_ndim ", normalized_ndim,
           " must be in [1, ", x.dim(), "] for x ", shape_str(x.shape()));
  const Shape w_shape(x.shape().end() - normalized_ndim, x.shape().end());
  for (const Tensor* t : {&weight, &bias}) {
    if (!t->defined()) continue;
    KG_CHECK(t->shape() == w_shape, "layer_norm: weight/bias must be ", shape_str(w_shape), " for x ",
             shape_str(x.shape()), ", got ", shape_str(t->shape()));
    KG_CHECK(t->dtype() == x.dtype(), "layer_norm: weight/bias dtype ", dtype_name(t->dtype()), " differs from x's ",
             dtype_name(x.dtype()));
  }
  const int64_t N = numel_of(w_shape);
  KG_CHECK(N > 0, "layer_norm: normalising over an empty shape ", shape_str(w_shape));
  const int64_t R = x.numel() / N;
  const Tensor xc = x.detach().contiguous();
  const Tensor wc = weight.defined() ? weight.detach().contiguous() : Tensor();
  const Tensor bc = bias.defined() ? bias.detach().contiguous() : Tensor();
  Tensor y = empty(x.shape(), x.dtype()), mean = empty({R}, x.dtype()), rstd = empty({R}, x.dtype());
  detail::visit_float(x.dtype(), "layer_norm", [&]<class T>() {
    const T* px = xc.data<T>();
    const T* pw = wc.defined() ? wc.data<T>() : nullptr;
    const T* pb = bc.defined() ? bc.data<T>() : nullptr;
    T* py = y.data<T>();
    T* pm = mean.data<T>();
    T* pr = rstd.data<T>();
    parallel_for(0, R, std::max<int64_t>(1, 4096 / N), [&](int64_t r0, int64_t r1) {
      for (int64_t r = r0; r < r1; ++r) {
        const T* xr = px + r * N;
        double s = 0;
        for (int64_t j = 0; j < N; ++j) s += xr[j];
        const double m = s / static_cast<double>(N);
        double v = 0;
        for (int64_t j = 0; j < N; ++j) v += (xr[j] - m) * (xr[j] - m);
        const double rs = 1.0 / std::sqrt(v / static_cast<double>(N) + eps);
        pm[r] = static_cast<T>(m);
        pr[r] = static_cast<T>(rs);
        for (int64_t j = 0; j < N; ++j)
          py[r * N + j] = static_cast<T>((xr[j] - m) * rs * (pw ? pw[j] : 1.0) + (pb ? pb[j] : 0.0));
      }
    });
  });
  autograd::record<LayerNormBackward>(y, {x, weight, bias}, [&](LayerNormBackward& n) {
    n.x = xc;
    n.weight = wc;
    n.mean = mean;
    n.rstd = rstd;
    n.R = R;
    n.N = N;
    n.x_shape = x.shape();
    n.w_shape = w_shape;
  });
  return y;
}

}  // namespace kg

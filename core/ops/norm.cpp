// batch_norm and layer_norm. batch_norm views x as (B, C, S) and works per channel (parallel over C), one
// fused sweep per row pass (norm_rows.h: kernel-table SIMD for f32, plain loops for f64). Statistics
// accumulate in double, shifted by the channel's first value so that the one-pass variance does not cancel
// for data with a large mean; rows are normalised about the mean rounded to x's dtype, corrected in double.
#include "core/ops/norm.h"

#include <atomic>
#include <cmath>
#include <vector>

#include "core/autograd/node.h"
#include "core/ops.h"
#include "core/ops/dispatch.h"
#include "core/ops/norm_rows.h"
#include "core/parallel.h"

namespace kg {
namespace {

using namespace norm_detail;

constexpr int64_t kLongRow = 512;  // rows at least this long are processed channel by channel

/// In parallel over channel blocks: phase1(b, c) on every row of the block, then finish(c), then phase2(b,
/// c). Long rows go channel by channel, so phase 2 re-reads the channel from L2; short rows ((B, C) or (B, C,
/// small N)) go batch-major, so each phase streams the rows once instead of touching every cache line once
/// per channel.
template <class P1, class Fin, class P2>
void channel_phases(const BnDims& d, P1&& phase1, Fin&& finish, P2&& phase2) {
  parallel_for(0, d.C, channel_grain(d), [&](int64_t c0, int64_t c1) {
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
  });
}

struct BatchNormBackward final : autograd::Node, BnSaved {
  bool batch_stats = true;  // training statistics (else eval: running stats, constants)
  std::vector<Tensor> apply(const Tensor& g_in) override {
    const Tensor gy = g_in.contiguous();
    const bool need_x = needs_grad(0), need_w = needs_grad(1) && weight.defined(), need_b = needs_grad(2);
    std::vector<Tensor> grads = alloc_grads(need_x, need_w, need_b, gy.dtype());
    Tensor &gx = grads[0], &gw = grads[1], &gb = grads[2];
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
      const size_t C = static_cast<size_t>(d.C);
      std::vector<NormSums> sums(C, NormSums{0, 0});  // {sum(gy), sum(gy (x - pm))} per channel
      std::vector<BnDx<T>> k(C);
      channel_phases(
          d,
          [&](int64_t b, int64_t c) {
            if (!need_sums) return;
            const int64_t o = d.row(b, c);
            add_to(sums[static_cast<size_t>(c)], row_grad_stats(px + o, pg + o, pm[c], d.S));
          },
          [&](int64_t c) {
            const NormSums& s = sums[static_cast<size_t>(c)];
            // The rows were centred on pm[c], the mean rounded to T; dm = pm[c] - exact mean.
            const double dm = batch_stats ? static_cast<double>(pm[c]) - mean64[static_cast<size_t>(c)] : 0.0;
            const double sgxc = centred_sgx(s, dm);  // sum(gy (x - mean))
            if (need_w) gw.data<T>()[c] = static_cast<T>(sgxc * pr[c]);
            if (need_b) gb.data<T>()[c] = static_cast<T>(s.s1);
            k[static_cast<size_t>(c)] =
                bn_dx_coeffs<T>(pw ? pw[c] : 1.0, pr[c], s.s1, sgxc, dm, n, batch_stats);
          },
          [&](int64_t b, int64_t c) {
            if (!need_x) return;
            const int64_t o = d.row(b, c);
            const BnDx<T>& kc = k[static_cast<size_t>(c)];
            row_combine(pgx + o, px + o, pg + o, pm[c], kc.k1, kc.k2, kc.k3, d.S);
          });
    });
    return grads;
  }
  void release_saved() override { release_tensors(); }
  const char* name() const override { return "BatchNormBackward"; }
};

}  // namespace

Tensor batch_norm(const Tensor& x, const Tensor& weight, const Tensor& bias, const Tensor& running_mean,
                  const Tensor& running_var, bool training, double momentum, double eps) {
  check_bn_args("batch_norm", x, weight, bias, running_mean, running_var, eps);
  BnDims d;
  d.B = x.size(0);
  d.C = x.size(1);
  d.S = x.numel() / std::max<int64_t>(d.B * d.C, 1);
  const bool have_running = running_mean.defined();
  const bool batch_stats = training || !have_running;
  KG_CHECK(!training || d.n() > 1, "batch_norm: expected more than 1 value per channel when training, got x ",
           shape_str(x.shape()));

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
    const int64_t srm = have_running ? running_mean.stride(0) : 0,
                  srv = have_running ? running_var.stride(0) : 0;
    const double n = static_cast<double>(d.n());
    const size_t C = static_cast<size_t>(d.C);
    std::vector<NormSums> sums(C, NormSums{0, 0});  // about the channel's first value px[c * S]
    std::vector<BnAffine<T>> aff(C);
    channel_phases(
        d,
        [&](int64_t b, int64_t c) {
          if (!batch_stats) return;
          add_to(sums[static_cast<size_t>(c)], row_stats(px + d.row(b, c), px[c * d.S], d.S));
        },
        [&](int64_t c) {
          const NormSums& s = sums[static_cast<size_t>(c)];
          double m, var;
          if (batch_stats) {
            m = px[c * d.S] + s.s1 / n;
            var = std::max(0.0, (s.s2 - s.s1 * s.s1 / n) / n);
            if (training && have_running)
              update_running_stats(prm + c * srm, prv + c * srv, momentum, m, var, n);
          } else {
            m = prm[c * srm];
            var = prv[c * srv];
          }
          const double r = 1.0 / std::sqrt(var + eps);
          const BnAffine<T> f = bn_affine_coeffs<T>(m, r, pw ? pw[c] : 1.0, pb ? pb[c] : 0.0);
          pm[c] = f.centre;
          pr[c] = static_cast<T>(r);
          if (batch_stats) mean64[static_cast<size_t>(c)] = m;
          aff[static_cast<size_t>(c)] = f;
        },
        [&](int64_t b, int64_t c) {
          const int64_t o = d.row(b, c);
          const BnAffine<T>& f = aff[static_cast<size_t>(c)];
          row_affine(py + o, px + o, f.centre, f.scale, f.shift, d.S);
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

Tensor layer_norm(const Tensor& x, int64_t normalized_ndim, const Tensor& weight, const Tensor& bias,
                  double eps) {
  KG_CHECK(x.dtype() == DType::f32 || x.dtype() == DType::f64, "layer_norm: expected f32 or f64 x, got ",
           dtype_name(x.dtype()));
  KG_CHECK(normalized_ndim >= 1 && normalized_ndim <= x.dim(), "layer_norm: normalized_ndim ",
           normalized_ndim, " must be in [1, ", x.dim(), "] for x ", shape_str(x.shape()));
  const Shape w_shape(x.shape().end() - normalized_ndim, x.shape().end());
  for (const Tensor* t : {&weight, &bias}) {
    if (!t->defined()) continue;
    KG_CHECK(t->shape() == w_shape, "layer_norm: weight/bias must be ", shape_str(w_shape), " for x ",
             shape_str(x.shape()), ", got ", shape_str(t->shape()));
    KG_CHECK(t->dtype() == x.dtype(), "layer_norm: weight/bias dtype ", dtype_name(t->dtype()),
             " differs from x's ", dtype_name(x.dtype()));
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

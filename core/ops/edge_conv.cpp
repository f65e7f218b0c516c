// edge_bn_mish_max: EdgeConv's gather -> BatchNorm -> Mish -> max over K as one op. The composite writes and
// reads several (B, O, M, K) tensors (gather, sub, batch_norm, mish, max and their backward buffers: 50 MB
// each at 12,800 points and 64 channels); here the edges are recomputed from centre and feats whenever
// needed, from one feature row (N values, in L1/L2) per thread at a time.
#include "core/ops/edge_conv.h"

#include <algorithm>
#include <climits>
#include <cmath>
#include <string>
#include <type_traits>
#include <vector>

#include "core/autograd/node.h"
#include "core/kernels/kernels.h"
#include "core/kernels/ref/elementwise.h"
#include "core/ops.h"
#include "core/ops/dispatch.h"
#include "core/ops/norm.h"
#include "core/parallel.h"

namespace kg {
namespace {

Tensor contig(const Tensor& t) {
  NoGradGuard g;
  return t.detach().contiguous();
}

struct EdgeDims {
  int64_t B = 0, O = 0, M = 0, N = 0, K = 0;
  int64_t edges() const { return B * M * K; }
};

constexpr int64_t kMChunk = 64;  // centres per Mish buffer: 64 x K edge values stay in L1

/// Rows (of `per_row` edges each) per parallel chunk: tiny graphs (tests, gradchecks) stay on one thread,
/// where waking the pool would cost more than the work.
int64_t grain_for(int64_t per_row) { return std::max<int64_t>(1, 32768 / std::max<int64_t>(per_row, 1)); }

template <class T>
void mish_inplace(T* z, int64_t n) {
  if constexpr (std::is_same_v<T, float>) {
    kernels().mish(z, z, n);
  } else {
    for (int64_t i = 0; i < n; ++i) z[i] = ref::mish_scalar_ref(z[i]);
  }
}

template <class T>
void mish_grad(T* gx, const T* x, const T* gy, int64_t n) {
  if constexpr (std::is_same_v<T, float>) {
    kernels().mish_backward(gx, x, gy, n);
  } else {
    for (int64_t i = 0; i < n; ++i) gx[i] = gy[i] * ref::mish_grad_scalar_ref(x[i]);
  }
}

/// First index of the maximum of v[0, K); a NaN is the maximum (its first occurrence), as in max().
template <class T>
int32_t first_max(const T* v, int64_t K) {
  int32_t bi = 0;
  T best = v[0];
  for (int64_t k = 1; k < K; ++k) {
    const T x = v[k];
    if (x != x ? best == best : x > best) {
      best = x;
      bi = static_cast<int32_t>(k);
    }
  }
  return bi;
}

/// Per channel o: sums of (e - s) and (e - s)² over all (b, m, k), shifted by s = the channel's first edge so
/// that a large mean does not cancel the variance (batch_norm's rule). Returns mean and biased variance.
template <class T>
void edge_stats(const T* c, const T* t, const int32_t* idx, const EdgeDims& d, std::vector<double>& mean,
                std::vector<double>& var) {
  const double n = static_cast<double>(d.edges());
  parallel_for(0, d.O, grain_for(d.edges()), [&](int64_t o0, int64_t o1) {
    for (int64_t o = o0; o < o1; ++o) {
      const T s = c[o * d.M] - t[o * d.N + idx[0]];
      double s1 = 0, s2 = 0;
      for (int64_t b = 0; b < d.B; ++b) {
        const T* cr = c + (b * d.O + o) * d.M;
        const T* tr = t + (b * d.O + o) * d.N;
        const int32_t* ir = idx + b * d.M * d.K;
        for (int64_t m = 0; m < d.M; ++m) {
          // K (16) values summed in T first: short sums lose nothing that matters next to the double total.
          T p1 = 0, p2 = 0;
          const T cm = cr[m];
          for (int64_t k = 0; k < d.K; ++k) {
            const T v = (cm - tr[ir[m * d.K + k]]) - s;
            p1 += v;
            p2 += v * v;
          }
          s1 += p1;
          s2 += p2;
        }
      }
      mean[static_cast<size_t>(o)] = static_cast<double>(s) + s1 / n;
      var[static_cast<size_t>(o)] = std::max(0.0, (s2 - s1 * s1 / n) / n);
    }
  });
}

struct EdgeBnMishMaxBackward final : autograd::Node {
  Tensor centre, feats, idx32, arg;  // contiguous: (B, O, M), (B, O, N), (B, M, K) i32, (B, O, M) i32
  Tensor weight;                     // detached (O) or undefined
  std::vector<double> mean, rstd, scale, shift;
  EdgeDims d;
  bool batch_stats = true;

  std::vector<Tensor> apply(const Tensor& g_in) override {
    const Tensor g = contig(g_in);
    Tensor dc = empty({d.B, d.O, d.M}, g.dtype()), dt = empty({d.B, d.O, d.N}, g.dtype());
    Tensor dw, db;
    detail::visit_float(g.dtype(), name(), [&]<class T>() {
      const T* pc = centre.data<T>();
      const T* pt = feats.data<T>();
      const T* pg = g.data<T>();
      const int32_t* pi = idx32.data<int32_t>();
      const int32_t* pa = arg.data<int32_t>();
      const T* pw = weight.defined() ? weight.data<T>() : nullptr;
      // h = dL/dz at each output's arg-max edge (the only edge with a non-zero upstream gradient), and the
      // per-channel sums that give the weight / bias gradients and the batch-statistics terms.
      Tensor h = empty({d.B, d.O, d.M}, g.dtype());
      T* ph = h.data<T>();
      std::vector<double> sum_h(static_cast<size_t>(d.O)), sum_hx(static_cast<size_t>(d.O));
      parallel_for(0, d.O, grain_for(d.B * d.M), [&](int64_t o0, int64_t o1) {
        std::vector<T> z(static_cast<size_t>(d.M));
        for (int64_t o = o0; o < o1; ++o) {
          const T sc = static_cast<T>(scale[static_cast<size_t>(o)]),
                  sh = static_cast<T>(shift[static_cast<size_t>(o)]);
          const double mu = mean[static_cast<size_t>(o)], rs = rstd[static_cast<size_t>(o)];
          double s1 = 0, s2 = 0;
          for (int64_t b = 0; b < d.B; ++b) {
            const int64_t r = b * d.O + o;
            const T* cr = pc + r * d.M;
            const T* tr = pt + r * d.N;
            const int32_t* ir = pi + b * d.M * d.K;
            const int32_t* ar = pa + r * d.M;
            for (int64_t m = 0; m < d.M; ++m)
              z[static_cast<size_t>(m)] = (cr[m] - tr[ir[m * d.K + ar[m]]]) * sc + sh;
            mish_grad(ph + r * d.M, z.data(), pg + r * d.M, d.M);
            for (int64_t m = 0; m < d.M; ++m) {
              const double e = static_cast<double>(cr[m] - tr[ir[m * d.K + ar[m]]]);
              s1 += ph[r * d.M + m];
              s2 += ph[r * d.M + m] * (e - mu) * rs;
            }
          }
          sum_h[static_cast<size_t>(o)] = s1;
          sum_hx[static_cast<size_t>(o)] = s2;
        }
      });
      if (needs_grad(2) && pw) {
        std::vector<T> v(sum_hx.begin(), sum_hx.end());
        dw = from_vector(v, {d.O});
      }
      if (needs_grad(3)) {
        std::vector<T> v(sum_h.begin(), sum_h.end());
        db = from_vector(v, {d.O});
      }
      if (!needs_grad(0) && !needs_grad(1)) return;
      // de = a (dz − mean(dz) − x̂ mean(dz x̂)) on every edge (batch statistics) or a dz (running statistics),
      // with a = weight · rstd; dcentre sums de over k, dfeats scatters −de to the neighbour. One thread owns
      // one (b, o) feature row, so the scatter is race free.
      const double n = static_cast<double>(d.edges());
      T* pdc = dc.data<T>();
      T* pdt = dt.data<T>();
      parallel_for(0, d.B * d.O, grain_for(d.M * d.K), [&](int64_t r0, int64_t r1) {
        for (int64_t r = r0; r < r1; ++r) {
          const int64_t b = r / d.O, o = r % d.O;
          const size_t oi = static_cast<size_t>(o);
          const double a = (pw ? static_cast<double>(pw[o]) : 1.0) * rstd[oi];
          const T* cr = pc + r * d.M;
          const T* tr = pt + r * d.N;
          const int32_t* ir = pi + b * d.M * d.K;
          const int32_t* ar = pa + r * d.M;
          const T* hr = ph + r * d.M;
          T* dcr = pdc + r * d.M;
          T* dtr = pdt + r * d.N;
          std::fill(dtr, dtr + d.N, T(0));
          const T at = static_cast<T>(a);
          if (!batch_stats) {
            for (int64_t m = 0; m < d.M; ++m) {
              const T de = at * hr[m];
              dcr[m] = de;
              dtr[ir[m * d.K + ar[m]]] -= de;
            }
            continue;
          }
          const T am1 = static_cast<T>(a * sum_h[oi] / n);
          const T q = static_cast<T>(a * sum_hx[oi] / n * rstd[oi]);
          const T mu = static_cast<T>(mean[oi]);
          for (int64_t m = 0; m < d.M; ++m) {
            const T cm = cr[m];
            const int32_t* im = ir + m * d.K;
            T acc = 0;
            for (int64_t k = 0; k < d.K; ++k) {
              const T de = -am1 - q * ((cm - tr[im[k]]) - mu);
              acc += de;
              dtr[im[k]] -= de;
            }
            const T top = at * hr[m];  // the arg-max edge's own term
            dcr[m] = acc + top;
            dtr[im[ar[m]]] -= top;
          }
        }
      });
    });
    return {needs_grad(0) ? dc : Tensor(), needs_grad(1) ? dt : Tensor(), dw, db};
  }
  void release_saved() override { centre = feats = idx32 = arg = weight = Tensor(); }
  const char* name() const override { return "EdgeBnMishMaxBackward"; }
};

void check_channel(const Tensor& t, int64_t O, DType dt, const char* what) {
  if (!t.defined()) return;
  KG_CHECK(t.dim() == 1 && t.size(0) == O, "edge_bn_mish_max: ", what, " must be (", O, "), got ",
           shape_str(t.shape()));
  KG_CHECK(t.dtype() == dt, "edge_bn_mish_max: ", what, " dtype ", dtype_name(t.dtype()),
           " differs from feats' ", dtype_name(dt));
}

}  // namespace

Tensor edge_bn_mish_max(const Tensor& centre, const Tensor& feats, const Tensor& idx, const Tensor& weight,
                        const Tensor& bias, const Tensor& running_mean, const Tensor& running_var,
                        bool training, double momentum, double eps) {
  KG_CHECK(feats.defined() && feats.dim() == 3, "edge_bn_mish_max: expected feats (B, O, N), got ",
           feats.defined() ? shape_str(feats.shape()) : std::string("undefined"));
  KG_CHECK(feats.dtype() == DType::f32 || feats.dtype() == DType::f64,
           "edge_bn_mish_max: expected f32 or f64 feats, got ", dtype_name(feats.dtype()));
  EdgeDims d;
  d.B = feats.size(0);
  d.O = feats.size(1);
  d.N = feats.size(2);
  KG_CHECK(
      idx.defined() && idx.dim() == 3 && idx.dtype() == DType::i64 && idx.size(0) == d.B && idx.size(2) >= 1,
      "edge_bn_mish_max: expected idx (B = ", d.B, ", M, K >= 1) i64, got ",
      idx.defined() ? shape_str(idx.shape()) + " " + dtype_name(idx.dtype()) : std::string("undefined"));
  d.M = idx.size(1);
  d.K = idx.size(2);
  KG_CHECK(centre.defined() && centre.dim() == 3 && centre.size(0) == d.B && centre.size(1) == d.O &&
               centre.size(2) == d.M && centre.dtype() == feats.dtype(),
           "edge_bn_mish_max: expected centre (", d.B, ", ", d.O, ", ", d.M, ") ", dtype_name(feats.dtype()),
           ", got ",
           centre.defined() ? shape_str(centre.shape()) + " " + dtype_name(centre.dtype())
                            : std::string("undefined"));
  KG_CHECK(d.N <= INT32_MAX, "edge_bn_mish_max: N = ", d.N, " points is more than the 2^31 - 1 supported");
  check_channel(weight, d.O, feats.dtype(), "weight");
  check_channel(bias, d.O, feats.dtype(), "bias");
  check_channel(running_mean, d.O, feats.dtype(), "running_mean");
  check_channel(running_var, d.O, feats.dtype(), "running_var");
  KG_CHECK(running_mean.defined() == running_var.defined(),
           "edge_bn_mish_max: give both running_mean and running_var, or neither");
  const bool have_running = running_mean.defined();
  KG_CHECK(!have_running || (!running_mean.requires_grad() && !running_var.requires_grad()),
           "edge_bn_mish_max: running stats must not require grad (they are buffers updated in place)");
  const bool batch_stats = training || !have_running;
  KG_CHECK(!batch_stats || d.edges() > 1,
           "edge_bn_mish_max: expected more than 1 edge per channel for batch "
           "statistics, got idx ",
           shape_str(idx.shape()));
  KG_CHECK(eps >= 0, "edge_bn_mish_max: eps must be >= 0, got ", eps);

  // i32 copy of idx, validated (half the bytes of i64 in the passes over the edges).
  const Tensor ic = contig(idx);
  Tensor idx32 = empty(ic.shape(), DType::i32);
  {
    const int64_t* p = ic.data<int64_t>();
    int32_t* q = idx32.data<int32_t>();
    for (int64_t i = 0; i < ic.numel(); ++i) {
      KG_CHECK(p[i] >= 0 && p[i] < d.N, "edge_bn_mish_max: index value ", p[i], " at flat position ", i,
               " of idx (shape ", shape_str(idx.shape()), ") is out of range for N = ", d.N);
      q[i] = static_cast<int32_t>(p[i]);
    }
  }
  const Tensor cc = contig(centre), tc = contig(feats);
  Tensor out = empty({d.B, d.O, d.M}, feats.dtype());
  Tensor arg = empty({d.B, d.O, d.M}, DType::i32);
  std::vector<double> mean(static_cast<size_t>(d.O)), var(static_cast<size_t>(d.O)), rstd(mean.size()),
      scale(mean.size()), shift(mean.size());
  detail::visit_float(feats.dtype(), "edge_bn_mish_max", [&]<class T>() {
    const T* pc = cc.data<T>();
    const T* pt = tc.data<T>();
    const int32_t* pi = idx32.data<int32_t>();
    const Tensor wc = weight.defined() ? contig(weight) : Tensor(),
                 bc = bias.defined() ? contig(bias) : Tensor();
    const T* pw = wc.defined() ? wc.data<T>() : nullptr;
    const T* pb = bc.defined() ? bc.data<T>() : nullptr;
    if (batch_stats && d.M > 0) {
      edge_stats<T>(pc, pt, pi, d, mean, var);
      if (training && have_running) {
        const double n = static_cast<double>(d.edges());
        T* prm = running_mean.data<T>();
        T* prv = running_var.data<T>();
        const int64_t srm = running_mean.stride(0), srv = running_var.stride(0);
        for (int64_t o = 0; o < d.O; ++o) {
          const size_t oi = static_cast<size_t>(o);
          prm[o * srm] = static_cast<T>((1.0 - momentum) * prm[o * srm] + momentum * mean[oi]);
          prv[o * srv] = static_cast<T>((1.0 - momentum) * prv[o * srv] + momentum * var[oi] * n / (n - 1.0));
        }
      }
    } else if (!batch_stats) {
      for (int64_t o = 0; o < d.O; ++o) {
        mean[static_cast<size_t>(o)] =
            static_cast<double>(running_mean.data<T>()[o * running_mean.stride(0)]);
        var[static_cast<size_t>(o)] = static_cast<double>(running_var.data<T>()[o * running_var.stride(0)]);
      }
    }
    for (int64_t o = 0; o < d.O; ++o) {
      const size_t oi = static_cast<size_t>(o);
      // As batch_norm: the forward affine from the double statistics, the backward from them rounded to T.
      const double r = 1.0 / std::sqrt(var[oi] + eps);
      scale[oi] = (pw ? static_cast<double>(pw[o]) : 1.0) * r;
      shift[oi] = (pb ? static_cast<double>(pb[o]) : 0.0) - mean[oi] * scale[oi];
      mean[oi] = static_cast<double>(static_cast<T>(mean[oi]));
      rstd[oi] = static_cast<double>(static_cast<T>(r));
    }
    T* po = out.data<T>();
    int32_t* pa = arg.data<int32_t>();
    parallel_for(0, d.B * d.O, grain_for(d.M * d.K), [&](int64_t r0, int64_t r1) {
      // z is laid out (K, mc): the max over k is then an elementwise maximum across K rows of mc centres
      // (vectorised, no data-dependent branch) instead of a branchy scan per centre.
      std::vector<T> z(static_cast<size_t>(kMChunk * d.K)), col(static_cast<size_t>(d.K));
      T best[kMChunk];
      int32_t bi[kMChunk];
      for (int64_t r = r0; r < r1; ++r) {
        const int64_t b = r / d.O, o = r % d.O;
        const T sc = static_cast<T>(scale[static_cast<size_t>(o)]),
                sh = static_cast<T>(shift[static_cast<size_t>(o)]);
        const T* cr = pc + r * d.M;
        const T* tr = pt + r * d.N;
        const int32_t* ir = pi + b * d.M * d.K;
        for (int64_t m0 = 0; m0 < d.M; m0 += kMChunk) {
          const int64_t mc = std::min(kMChunk, d.M - m0);
          for (int64_t m = 0; m < mc; ++m) {
            const T cm = cr[m0 + m];
            const int32_t* im = ir + (m0 + m) * d.K;
            for (int64_t k = 0; k < d.K; ++k) z[static_cast<size_t>(k * mc + m)] = (cm - tr[im[k]]) * sc + sh;
          }
          mish_inplace(z.data(), mc * d.K);
          const T* zp = z.data();
          int nan = 0;
          for (int64_t m = 0; m < mc; ++m) best[m] = zp[m];
          for (int64_t k = 0; k < d.K; ++k)
            for (int64_t m = 0; m < mc; ++m) {
              const T v = zp[k * mc + m];
              nan |= static_cast<int>(v != v);
              best[m] = v > best[m] ? v : best[m];
            }
          for (int64_t m = 0; m < mc; ++m) bi[m] = 0;
          for (int64_t k = d.K; k-- > 0;)
            for (int64_t m = 0; m < mc; ++m)
              bi[m] = zp[k * mc + m] == best[m] ? static_cast<int32_t>(k) : bi[m];
          for (int64_t m = 0; m < mc; ++m) {
            int32_t a = bi[m];
            if (nan) {  // rare: NaN features; the scalar rule makes the first NaN the maximum
              for (int64_t k = 0; k < d.K; ++k) col[static_cast<size_t>(k)] = zp[k * mc + m];
              a = first_max(col.data(), d.K);
            }
            po[r * d.M + m0 + m] = zp[a * mc + m];
            pa[r * d.M + m0 + m] = a;
          }
        }
      }
    });
  });
  autograd::record<EdgeBnMishMaxBackward>(out, {centre, feats, weight, bias}, [&](EdgeBnMishMaxBackward& n) {
    n.centre = cc;
    n.feats = tc;
    n.idx32 = idx32;
    n.arg = arg;
    n.weight = weight.defined() ? contig(weight) : Tensor();
    n.mean = mean;
    n.rstd = rstd;
    n.scale = scale;
    n.shift = shift;
    n.d = d;
    n.batch_stats = batch_stats;
  });
  return out;
}

}  // namespace kg

// sync_batch_norm: batch_norm's training path with the per-channel sums reduced over processes. A separate
// op (not a flag of batch_norm in norm.cpp) so that the single-process path stays untouched. x is viewed as
// (B, C, S); channels run in parallel, f32 rows go through the kernel table in L1-sized chunks, f64 uses
// plain loops. All sums accumulate in double. Reductions happen on the calling thread, outside parallel_for.
#include "core/ops/sync_norm.h"

#include <algorithm>
#include <cmath>
#include <type_traits>
#include <vector>

#include "core/autograd/node.h"
#include "core/kernels/kernels.h"
#include "core/ops/dispatch.h"
#include "core/parallel.h"

namespace kg {
namespace {

constexpr int64_t kChunk = 2048;   // floats per L1-resident chunk
constexpr int64_t kShortRun = 32;  // shorter float runs use the plain loops

/// Per-row helpers over a contiguous run of n values.
template <class T>
struct Rows {
  static bool fast(int64_t n) { return std::is_same_v<T, float> && n >= kShortRun; }

  // sum(x)
  static double sum(const T* x, int64_t n) {
    double s = 0;
    if constexpr (std::is_same_v<T, float>) {
      if (fast(n)) {
        const KernelTable& k = kernels();
        for (int64_t i = 0; i < n; i += kChunk) s += k.sum(x + i, std::min(kChunk, n - i));
        return s;
      }
    }
    for (int64_t i = 0; i < n; ++i) s += x[i];
    return s;
  }
  // sum((x - m)^2)
  static double sq_dev(const T* x, int64_t n, T m) {
    double s = 0;
    if constexpr (std::is_same_v<T, float>) {
      if (fast(n)) {
        const KernelTable& k = kernels();
        float tmp[kChunk];
        for (int64_t i = 0; i < n; i += kChunk) {
          const int64_t len = std::min(kChunk, n - i);
          k.add_scalar(tmp, x + i, -m, len);
          k.mul(tmp, tmp, tmp, len);
          s += k.sum(tmp, len);
        }
        return s;
      }
    }
    for (int64_t i = 0; i < n; ++i) {
      const double d = static_cast<double>(x[i]) - m;
      s += d * d;
    }
    return s;
  }
  // sg += sum(gy), sgx += sum(gy * (x - m))
  static void grad_sums(const T* x, const T* gy, int64_t n, T m, double& sg, double& sgx) {
    if constexpr (std::is_same_v<T, float>) {
      if (fast(n)) {
        const KernelTable& k = kernels();
        float tmp[kChunk];
        for (int64_t i = 0; i < n; i += kChunk) {
          const int64_t len = std::min(kChunk, n - i);
          sg += k.sum(gy + i, len);
          k.add_scalar(tmp, x + i, -m, len);
          k.mul(tmp, tmp, gy + i, len);
          sgx += k.sum(tmp, len);
        }
        return;
      }
    }
    for (int64_t i = 0; i < n; ++i) {
      sg += gy[i];
      sgx += static_cast<double>(gy[i]) * (x[i] - m);
    }
  }
  // y = a * x + c
  static void affine(T* y, const T* x, int64_t n, T a, T c) {
    if constexpr (std::is_same_v<T, float>) {
      if (fast(n)) {
        const KernelTable& k = kernels();
        for (int64_t i = 0; i < n; i += kChunk) {
          const int64_t len = std::min(kChunk, n - i);
          k.mul_scalar(y + i, x + i, a, len);
          k.add_scalar(y + i, y + i, c, len);
        }
        return;
      }
    }
    for (int64_t i = 0; i < n; ++i) y[i] = a * x[i] + c;
  }
  // dx = k1 * gy + k2 * x + k3
  static void combine(T* dx, const T* x, const T* gy, int64_t n, T k1, T k2, T k3) {
    if constexpr (std::is_same_v<T, float>) {
      if (fast(n)) {
        const KernelTable& k = kernels();
        for (int64_t i = 0; i < n; i += kChunk) {
          const int64_t len = std::min(kChunk, n - i);
          k.mul_scalar(dx + i, x + i, k2, len);
          k.axpy(dx + i, gy + i, k1, len);
          k.add_scalar(dx + i, dx + i, k3, len);
        }
        return;
      }
    }
    for (int64_t i = 0; i < n; ++i) dx[i] = k1 * gy[i] + k2 * x[i] + k3;
  }
};

struct Dims {
  int64_t B = 0, C = 1, S = 1;
  int64_t row(int64_t b, int64_t c) const { return (b * C + c) * S; }
};

int64_t channel_grain(const Dims& d) { return std::max<int64_t>(1, 32768 / std::max<int64_t>(d.B * d.S, 1)); }

/// For every channel c: f(c), in parallel over channels.
template <class F>
void for_channels(const Dims& d, F&& f) {
  parallel_for(0, d.C, channel_grain(d), [&](int64_t c0, int64_t c1) {
    for (int64_t c = c0; c < c1; ++c) f(c);
  });
}

struct SyncBatchNormBackward final : autograd::Node {
  Tensor x;           // contiguous (B, C, S) data of the input
  Tensor weight;      // (C) or undefined
  Tensor mean, rstd;  // (C), x's dtype
  Dims d;
  double count = 0;  // values per channel over all processes
  std::shared_ptr<StatReducer> reducer;
  Shape x_shape;

  std::vector<Tensor> apply(const Tensor& g_in) override {
    if (released) autograd::throw_released(*this);
    const Tensor gy = g_in.contiguous();
    const bool need_x = needs_grad(0), need_w = needs_grad(1) && weight.defined(), need_b = needs_grad(2);
    Tensor gx = need_x ? empty(x_shape, gy.dtype()) : Tensor();
    Tensor gw = need_w ? empty({d.C}, gy.dtype()) : Tensor();
    Tensor gb = need_b ? empty({d.C}, gy.dtype()) : Tensor();
    const size_t C = static_cast<size_t>(d.C);
    detail::visit_float(gy.dtype(), "sync_batch_norm backward", [&]<class T>() {
      const T* px = x.data<T>();
      const T* pg = gy.data<T>();
      const T* pm = mean.data<T>();
      const T* pr = rstd.data<T>();
      const T* pw = weight.defined() ? weight.data<T>() : nullptr;
      // Local sums, laid out [sum(gy) | sum(gy (x - mean))] so one reduction covers both.
      std::vector<double> local(2 * C, 0.0);
      for_channels(d, [&](int64_t c) {
        double sg = 0, sgx = 0;
        for (int64_t b = 0; b < d.B; ++b)
          Rows<T>::grad_sums(px + d.row(b, c), pg + d.row(b, c), d.S, pm[c], sg, sgx);
        local[static_cast<size_t>(c)] = sg;
        local[C + static_cast<size_t>(c)] = sgx;
      });
      for (size_t c = 0; c < C; ++c) {
        if (need_w) gw.data<T>()[c] = static_cast<T>(local[C + c] * pr[c]);
        if (need_b) gb.data<T>()[c] = static_cast<T>(local[c]);
      }
      if (!need_x) return;
      // The same decision on every process (same graph), so the collective is matched.
      std::vector<double> global = local;
      reducer->sum(global.data(), static_cast<int64_t>(global.size()));
      T* pgx = gx.data<T>();
      for_channels(d, [&](int64_t c) {
        const size_t i = static_cast<size_t>(c);
        // dx = w r (gy - SG/N - xhat SGX r/N) = k1 gy + k2 x + k3, with the global sums SG, SGX and count N.
        const double w = pw ? pw[c] : 1.0, r = pr[c];
        const double a = w * r;
        const double k2 = -w * r * r * r * global[C + i] / count;
        const double k3 = -a * global[i] / count - k2 * pm[c];
        for (int64_t b = 0; b < d.B; ++b)
          Rows<T>::combine(pgx + d.row(b, c), px + d.row(b, c), pg + d.row(b, c), d.S, static_cast<T>(a),
                           static_cast<T>(k2), static_cast<T>(k3));
      });
    });
    return {gx, gw, gb};
  }
  void release_saved() override {
    x = weight = mean = rstd = Tensor();
    reducer.reset();
  }
  const char* name() const override { return "SyncBatchNormBackward"; }
};

void check_channel_tensor(const Tensor& t, const Tensor& x, int64_t C, const char* what) {
  if (!t.defined()) return;
  KG_CHECK(t.dim() == 1 && t.size(0) == C, "sync_batch_norm: ", what, " must be (", C, ") for x ",
           shape_str(x.shape()), ", got ", shape_str(t.shape()));
  KG_CHECK(t.dtype() == x.dtype(), "sync_batch_norm: ", what, " dtype ", dtype_name(t.dtype()),
           " differs from x's ", dtype_name(x.dtype()));
}

}  // namespace

Tensor sync_batch_norm(const Tensor& x, const Tensor& weight, const Tensor& bias, const Tensor& running_mean,
                       const Tensor& running_var, double momentum, double eps,
                       const std::shared_ptr<StatReducer>& reducer) {
  KG_CHECK(reducer != nullptr, "sync_batch_norm: no StatReducer given");
  KG_CHECK(x.dim() >= 2, "sync_batch_norm: expected x (B, C, ...), got ", shape_str(x.shape()));
  KG_CHECK(x.dtype() == DType::f32 || x.dtype() == DType::f64, "sync_batch_norm: expected f32 or f64 x, got ",
           dtype_name(x.dtype()));
  Dims d;
  d.B = x.size(0);
  d.C = x.size(1);
  for (int64_t i = 2; i < x.dim(); ++i) d.S *= x.size(i);
  check_channel_tensor(weight, x, d.C, "weight");
  check_channel_tensor(bias, x, d.C, "bias");
  check_channel_tensor(running_mean, x, d.C, "running_mean");
  check_channel_tensor(running_var, x, d.C, "running_var");
  KG_CHECK(running_mean.defined() == running_var.defined(),
           "sync_batch_norm: give both running_mean and running_var, or neither");
  const bool have_running = running_mean.defined();
  KG_CHECK(!have_running || (!running_mean.requires_grad() && !running_var.requires_grad()),
           "sync_batch_norm: running stats must not require grad (they are buffers updated in place)");
  KG_CHECK(eps >= 0, "sync_batch_norm: eps must be >= 0, got ", eps);

  const Tensor xc = x.detach().contiguous();
  Tensor y = empty(x.shape(), x.dtype());
  Tensor mean = empty({d.C}, x.dtype()), rstd = empty({d.C}, x.dtype());
  const size_t C = static_cast<size_t>(d.C);
  double count = 0;
  detail::visit_float(x.dtype(), "sync_batch_norm", [&]<class T>() {
    const T* px = xc.data<T>();
    // 1. Count and sum -> global mean.
    std::vector<double> s1(C + 1, 0.0);
    for_channels(d, [&](int64_t c) {
      double s = 0;
      for (int64_t b = 0; b < d.B; ++b) s += Rows<T>::sum(px + d.row(b, c), d.S);
      s1[static_cast<size_t>(c)] = s;
    });
    s1[C] = static_cast<double>(d.B * d.S);
    reducer->sum(s1.data(), static_cast<int64_t>(s1.size()));
    count = s1[C];
    KG_CHECK(count > 1, "sync_batch_norm: expected more than 1 value per channel over all processes, got ",
             count, " (x ", shape_str(x.shape()), " on this process)");
    // 2. Squares about the mean rounded to T; the exact correction -(m - m_T)^2 is applied below.
    T* pm = mean.data<T>();
    for (size_t c = 0; c < C; ++c) pm[c] = static_cast<T>(s1[c] / count);
    std::vector<double> s2(C, 0.0);
    for_channels(d, [&](int64_t c) {
      double s = 0;
      for (int64_t b = 0; b < d.B; ++b) s += Rows<T>::sq_dev(px + d.row(b, c), d.S, pm[c]);
      s2[static_cast<size_t>(c)] = s;
    });
    reducer->sum(s2.data(), static_cast<int64_t>(s2.size()));
    // 3. Finish the statistics (identically on every process) and normalise.
    const Tensor wc = weight.defined() ? weight.detach().contiguous() : Tensor();
    const Tensor bc = bias.defined() ? bias.detach().contiguous() : Tensor();
    const T* pw = wc.defined() ? wc.data<T>() : nullptr;
    const T* pb = bc.defined() ? bc.data<T>() : nullptr;
    T* pr = rstd.data<T>();
    std::vector<T> scale(C), shift(C);
    for (size_t c = 0; c < C; ++c) {
      const double m = s1[c] / count;
      const double dm = m - static_cast<double>(pm[c]);
      const double var = std::max(0.0, s2[c] / count - dm * dm);
      if (have_running) {
        T* prm = running_mean.data<T>() + static_cast<int64_t>(c) * running_mean.stride(0);
        T* prv = running_var.data<T>() + static_cast<int64_t>(c) * running_var.stride(0);
        *prm = static_cast<T>((1.0 - momentum) * *prm + momentum * m);
        *prv = static_cast<T>((1.0 - momentum) * *prv + momentum * var * count / (count - 1.0));
      }
      const double r = 1.0 / std::sqrt(var + eps);
      pr[c] = static_cast<T>(r);
      const double sc = (pw ? pw[c] : 1.0) * r;
      scale[c] = static_cast<T>(sc);
      shift[c] = static_cast<T>((pb ? pb[c] : 0.0) - m * sc);
    }
    T* py = y.data<T>();
    for_channels(d, [&](int64_t c) {
      const size_t i = static_cast<size_t>(c);
      for (int64_t b = 0; b < d.B; ++b)
        Rows<T>::affine(py + d.row(b, c), px + d.row(b, c), d.S, scale[i], shift[i]);
    });
  });
  autograd::record<SyncBatchNormBackward>(y, {x, weight, bias}, [&](SyncBatchNormBackward& nd) {
    nd.x = xc;
    nd.weight = weight.defined() ? weight.detach().contiguous() : Tensor();
    nd.mean = mean;
    nd.rstd = rstd;
    nd.d = d;
    nd.count = count;
    nd.reducer = reducer;
    nd.x_shape = x.shape();
  });
  return y;
}

}  // namespace kg

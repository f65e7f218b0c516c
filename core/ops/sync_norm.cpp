// sync_batch_norm: batch_norm's training path with the per-channel sums reduced over processes. A separate
// op (not a flag of batch_norm in norm.cpp) so that the single-process path stays untouched; the row passes
// and the per-channel arithmetic are shared with it (norm_rows.h). x is viewed as (B, C, S); channels run in
// parallel; all sums accumulate in double. Reductions happen on the calling thread, outside parallel_for.
#include "core/ops/sync_norm.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "core/autograd/node.h"
#include "core/ops/dispatch.h"
#include "core/ops/norm.h"
#include "core/ops/norm_rows.h"

namespace kg {
namespace {

using namespace norm_detail;

/// Sum over the channel's rows of f(row offset), f returning NormSums.
template <class F>
NormSums channel_sums(const BnDims& d, int64_t c, F&& f) {
  NormSums acc{0, 0};
  for (int64_t b = 0; b < d.B; ++b) add_to(acc, f(d.row(b, c)));
  return acc;
}

struct SyncBatchNormBackward final : autograd::Node, BnSaved {  // mean, mean64: the global mean
  double count = 0;                                             // values per channel over all processes
  std::shared_ptr<StatReducer> reducer;

  std::vector<Tensor> apply(const Tensor& g_in) override {
    const Tensor gy = g_in.contiguous();
    const bool need_x = needs_grad(0), need_w = needs_grad(1) && weight.defined(), need_b = needs_grad(2);
    std::vector<Tensor> grads = alloc_grads(need_x, need_w, need_b, gy.dtype());
    Tensor &gx = grads[0], &gw = grads[1], &gb = grads[2];
    const size_t C = static_cast<size_t>(d.C);
    detail::visit_float(gy.dtype(), "sync_batch_norm backward", [&]<class T>() {
      const T* px = x.data<T>();
      const T* pg = gy.data<T>();
      const T* pm = mean.data<T>();
      const T* pr = rstd.data<T>();
      const T* pw = weight.defined() ? weight.data<T>() : nullptr;
      // Local sums about pm, laid out [sum(gy) | sum(gy (x - pm))] so one reduction covers both.
      std::vector<double> local(2 * C, 0.0);
      for_channels(d, [&](int64_t c) {
        const NormSums s =
            channel_sums(d, c, [&](int64_t o) { return row_grad_stats(px + o, pg + o, pm[c], d.S); });
        local[static_cast<size_t>(c)] = s.s1;
        local[C + static_cast<size_t>(c)] = s.s2;
      });
      // dm = pm - exact mean: the rows were centred on the rounded mean (see bn_dx_coeffs).
      auto dm = [&](size_t c) { return static_cast<double>(pm[c]) - mean64[c]; };
      for (size_t c = 0; c < C; ++c) {
        if (need_w) gw.data<T>()[c] = static_cast<T>(centred_sgx({local[c], local[C + c]}, dm(c)) * pr[c]);
        if (need_b) gb.data<T>()[c] = static_cast<T>(local[c]);
      }
      if (!need_x) return;
      // The same decision on every process (same graph), so the collective is matched.
      std::vector<double> global = local;
      reducer->sum(global.data(), static_cast<int64_t>(global.size()));
      T* pgx = gx.data<T>();
      for_channels(d, [&](int64_t c) {
        const size_t i = static_cast<size_t>(c);
        const NormSums g{global[i], global[C + i]};
        const BnDx<T> k =
            bn_dx_coeffs<T>(pw ? pw[c] : 1.0, pr[c], g.s1, centred_sgx(g, dm(i)), dm(i), count, true);
        for (int64_t b = 0; b < d.B; ++b) {
          const int64_t o = d.row(b, c);
          row_combine(pgx + o, px + o, pg + o, pm[c], k.k1, k.k2, k.k3, d.S);
        }
      });
    });
    return grads;
  }
  void release_saved() override {
    release_tensors();
    reducer.reset();
  }
  const char* name() const override { return "SyncBatchNormBackward"; }
};

}  // namespace

Tensor sync_batch_norm(const Tensor& x, const Tensor& weight, const Tensor& bias, const Tensor& running_mean,
                       const Tensor& running_var, double momentum, double eps,
                       const std::shared_ptr<StatReducer>& reducer) {
  KG_CHECK(reducer != nullptr, "sync_batch_norm: no StatReducer given");
  check_bn_args("sync_batch_norm", x, weight, bias, running_mean, running_var, eps);
  BnDims d;
  d.B = x.size(0);
  d.C = x.size(1);
  for (int64_t i = 2; i < x.dim(); ++i) d.S *= x.size(i);
  const bool have_running = running_mean.defined();

  const Tensor xc = x.detach().contiguous();
  Tensor y = empty(x.shape(), x.dtype());
  Tensor mean = empty({d.C}, x.dtype()), rstd = empty({d.C}, x.dtype());
  const size_t C = static_cast<size_t>(d.C);
  std::vector<double> mean64(C, 0.0);
  double count = 0;
  detail::visit_float(x.dtype(), "sync_batch_norm", [&]<class T>() {
    const T* px = xc.data<T>();
    const double n_local = static_cast<double>(d.n());
    // 1. Count and sum -> global mean. Each process sums about its channel's first value (no float
    //    cancellation for a large mean) and adds the shift back in double.
    std::vector<double> s1(C + 1, 0.0);
    for_channels(d, [&](int64_t c) {
      const T shift = d.n() > 0 ? px[d.row(0, c)] : T(0);
      const NormSums s = channel_sums(d, c, [&](int64_t o) { return row_stats(px + o, shift, d.S); });
      s1[static_cast<size_t>(c)] = s.s1 + n_local * static_cast<double>(shift);
    });
    s1[C] = n_local;
    reducer->sum(s1.data(), static_cast<int64_t>(s1.size()));
    count = s1[C];
    KG_CHECK(count > 1, "sync_batch_norm: expected more than 1 value per channel over all processes, got ",
             count, " (x ", shape_str(x.shape()), " on this process)");
    // 2. Squares about the mean rounded to T; the exact correction -(m - m_T)^2 is applied below.
    T* pm = mean.data<T>();
    for (size_t c = 0; c < C; ++c) {
      mean64[c] = s1[c] / count;
      pm[c] = static_cast<T>(mean64[c]);
    }
    std::vector<double> s2(C, 0.0);
    for_channels(d, [&](int64_t c) {
      s2[static_cast<size_t>(c)] =
          channel_sums(d, c, [&](int64_t o) { return row_stats(px + o, pm[c], d.S); }).s2;
    });
    reducer->sum(s2.data(), static_cast<int64_t>(s2.size()));
    // 3. Finish the statistics (identically on every process) and normalise.
    const Tensor wc = weight.defined() ? weight.detach().contiguous() : Tensor();
    const Tensor bc = bias.defined() ? bias.detach().contiguous() : Tensor();
    const T* pw = wc.defined() ? wc.data<T>() : nullptr;
    const T* pb = bc.defined() ? bc.data<T>() : nullptr;
    T* pr = rstd.data<T>();
    std::vector<BnAffine<T>> aff(C);
    for (size_t c = 0; c < C; ++c) {
      const double m = mean64[c];
      const double dm = m - static_cast<double>(pm[c]);
      const double var = std::max(0.0, s2[c] / count - dm * dm);
      if (have_running)
        update_running_stats(running_mean.data<T>() + static_cast<int64_t>(c) * running_mean.stride(0),
                             running_var.data<T>() + static_cast<int64_t>(c) * running_var.stride(0),
                             momentum, m, var, count);
      const double r = 1.0 / std::sqrt(var + eps);
      pr[c] = static_cast<T>(r);
      aff[c] = bn_affine_coeffs<T>(m, r, pw ? pw[c] : 1.0, pb ? pb[c] : 0.0);  // centre == pm[c]
    }
    T* py = y.data<T>();
    for_channels(d, [&](int64_t c) {
      const BnAffine<T>& f = aff[static_cast<size_t>(c)];
      for (int64_t b = 0; b < d.B; ++b) {
        const int64_t o = d.row(b, c);
        row_affine(py + o, px + o, f.centre, f.scale, f.shift, d.S);
      }
    });
  });
  autograd::record<SyncBatchNormBackward>(y, {x, weight, bias}, [&](SyncBatchNormBackward& nd) {
    nd.x = xc;
    nd.weight = weight.defined() ? weight.detach().contiguous() : Tensor();
    nd.mean = mean;
    nd.rstd = rstd;
    nd.mean64 = std::move(mean64);
    nd.d = d;
    nd.count = count;
    nd.reducer = reducer;
    nd.x_shape = x.shape();
  });
  return y;
}

}  // namespace kg

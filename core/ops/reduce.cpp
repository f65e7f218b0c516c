// sum and mean over dims. The reduction is laid out as (outer, reduced, inner) after permuting the reduced
// dims together, so one loop serves every case; f32 accumulates in double.
// Then max/min with indices, max/min of all elements, argmax, var and norm (declared in core/ops/reduce.h).
// Max/min scan the dim as (outer, D, inner) of the contiguous input and keep the first occurrence of the
// extreme value (NaN counts as the extreme, as in PyTorch); their backward scatters the gradient to that
// index. var and norm are composites of sum/mean with a node of their own for norm (its gradient at 0 is
// chosen as 0).
#include "core/ops/reduce.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "core/autograd/node.h"
#include "core/kernels/kernels.h"
#include "core/ops.h"
#include "core/ops/dispatch.h"
#include "core/ops/strided.h"
#include "core/parallel.h"

namespace kg {
namespace {

std::vector<int64_t> normalize_dims(const std::vector<int64_t>& dims, int64_t ndim, const char* op) {
  std::vector<int64_t> r;
  for (int64_t d : dims) r.push_back(normalize_dim(d, ndim, op));
  std::sort(r.begin(), r.end());
  KG_CHECK(std::adjacent_find(r.begin(), r.end()) == r.end(), op, ": a dim is repeated");
  return r;
}

Shape reduced_shape(const Shape& s, const std::vector<int64_t>& dims, bool keepdim) {
  Shape out;
  for (int64_t d = 0; d < static_cast<int64_t>(s.size()); ++d) {
    const bool red = std::binary_search(dims.begin(), dims.end(), d);
    if (!red) {
      out.push_back(s[static_cast<size_t>(d)]);
    } else if (keepdim) {
      out.push_back(1);
    }
  }
  return out;
}

/// Sum of x over dims into a new tensor of reduced_shape(keepdim=true).
Tensor sum_impl(const Tensor& x, const std::vector<int64_t>& dims) {
  const int64_t nd = x.dim();
  // Permute kept dims first, reduced dims last, and view as (kept, reduced).
  std::vector<int64_t> perm;
  int64_t kept = 1, red = 1;
  for (int64_t d = 0; d < nd; ++d)
    if (!std::binary_search(dims.begin(), dims.end(), d)) {
      perm.push_back(d);
      kept *= x.size(d);
    }
  for (int64_t d : dims) {
    perm.push_back(d);
    red *= x.size(d);
  }
  Tensor out = empty(reduced_shape(x.shape(), dims, true), x.dtype());
  // When the reduced dims are the leading ones of a contiguous tensor, sum rows (vectorisable, no copy).
  bool leading = x.is_contiguous();
  for (size_t i = 0; i < dims.size() && leading; ++i) leading = dims[i] == static_cast<int64_t>(i);
  detail::visit_float(x.dtype(), "sum", [&]<class T>() {
    T* po = out.data<T>();
    if (leading && !dims.empty()) {
      const T* px = x.data<T>();
      parallel_for(0, kept, 4096, [&](int64_t b, int64_t e) {
        std::vector<double> acc(static_cast<size_t>(e - b), 0.0);
        for (int64_t r = 0; r < red; ++r) {
          const T* row = px + r * kept;
          for (int64_t j = b; j < e; ++j) acc[static_cast<size_t>(j - b)] += row[j];
        }
        for (int64_t j = b; j < e; ++j) po[j] = static_cast<T>(acc[static_cast<size_t>(j - b)]);
      });
      return;
    }
    Tensor xp = x.permute(perm).contiguous();
    const T* px = xp.data<T>();
    parallel_for(0, kept, std::max<int64_t>(1, 16384 / std::max<int64_t>(red, 1)), [&](int64_t b, int64_t e) {
      for (int64_t j = b; j < e; ++j) {
        // Four independent double sums (interleaved, combined pairwise): one chain waited out the adder's
        // latency on every element. Rows shorter than 4 sum exactly as before.
        const T* row = px + j * red;
        double a0 = 0.0, a1 = 0.0, a2 = 0.0, a3 = 0.0;
        int64_t r = 0;
        for (; r + 4 <= red; r += 4) {
          a0 += row[r];
          a1 += row[r + 1];
          a2 += row[r + 2];
          a3 += row[r + 3];
        }
        for (; r < red; ++r) a0 += row[r];
        po[j] = static_cast<T>((a0 + a1) + (a2 + a3));
      }
    });
  });
  return out;
}

struct SumBackward final : autograd::Node {
  Shape kept_shape;  // the output shape with keepdim
  Shape in_shape;
  std::vector<Tensor> apply(const Tensor& g) override {
    return {g.reshape(kept_shape).expand(in_shape).contiguous()};
  }
  const char* name() const override { return "SumBackward"; }
};

}  // namespace

Tensor sum(const Tensor& x, const std::vector<int64_t>& dims_in, bool keepdim) {
  const std::vector<int64_t> dims = normalize_dims(dims_in, x.dim(), "sum");
  Tensor out;
  {
    NoGradGuard g;  // the permute/contiguous inside are implementation details
    out = sum_impl(x, dims);
    if (!keepdim) out = out.reshape(reduced_shape(x.shape(), dims, false));
  }
  autograd::record<SumBackward>(out, {x}, [&](SumBackward& n) {
    n.kept_shape = reduced_shape(x.shape(), dims, true);
    n.in_shape = x.shape();
  });
  return out;
}

Tensor sum(const Tensor& x) {
  std::vector<int64_t> all(static_cast<size_t>(x.dim()));
  for (int64_t d = 0; d < x.dim(); ++d) all[static_cast<size_t>(d)] = d;
  if (all.empty()) return mul(x, 1.0);
  return sum(x, all, false);
}

Tensor mean(const Tensor& x, const std::vector<int64_t>& dims_in, bool keepdim) {
  const std::vector<int64_t> dims = normalize_dims(dims_in, x.dim(), "mean");
  int64_t count = 1;
  for (int64_t d : dims) count *= x.size(d);
  KG_CHECK(count > 0, "mean: reducing over an empty dim of shape ", shape_str(x.shape()));
  return mul(sum(x, dims, keepdim), 1.0 / static_cast<double>(count));
}

Tensor mean(const Tensor& x) {
  KG_CHECK(x.numel() > 0, "mean: empty tensor");
  return mul(sum(x), 1.0 / static_cast<double>(x.numel()));
}

}  // namespace kg

// ---- max / min with indices, argmax, var, norm ----

namespace kg {
namespace {

Tensor contig(const Tensor& t) {
  NoGradGuard g;
  return t.contiguous();
}

using detail::Layout3;
using detail::layout_around;

/// Whether v replaces the current best: strictly better, or the first NaN (which then stays).
template <bool IsMax, class T>
inline bool better(T v, T best) {
  if constexpr (std::is_floating_point_v<T>) {
    if (v != v) return best == best;
  }
  return IsMax ? v > best : v < best;
}

constexpr int64_t kColChunk = 512;
// Rows at most this long (max over K = 16 neighbours) are transposed in blocks of about kRowBlock elements,
// so the max runs as SIMD elementwise maxima across rows instead of a horizontal reduction per row.
constexpr int64_t kShortRow = 64;
constexpr int64_t kRowBlock = 4096;

/// f32 columns: vals[j] / idx[j] = extreme of x[d * ld + j] over d < D and its first index. The value comes
/// from the table's NaN-propagating maximum/minimum, the index from a branch-free backward scan for equality
/// (NaN columns, where equality never holds, take their first NaN). bi: J ints of scratch.
template <bool IsMax>
void extreme_cols_f32(float* vals, int64_t* idx, const float* x, int64_t D, int64_t ld, int64_t J,
                      int32_t* bi) {
  const KernelTable& k = kernels();
  std::copy(x, x + J, vals);
  for (int64_t d = 1; d < D; ++d) (IsMax ? k.maximum : k.minimum)(vals, vals, x + d * ld, J);
  const int32_t none = static_cast<int32_t>(D);
  std::fill(bi, bi + J, none);
  for (int64_t d = D; d-- > 0;) {
    const float* __restrict xr = x + d * ld;
    const float* __restrict v = vals;
    int32_t* __restrict b = bi;
    const int32_t di = static_cast<int32_t>(d);
    // Fixed 16-wide steps so -O2's cheap vectoriser takes the loop (it skips loops needing an epilogue), and
    // mask arithmetic rather than ?: (which became a mispredicted branch on the float compare).
    int64_t j = 0;
    for (; j + 16 <= J; j += 16)
      for (int q = 0; q < 16; ++q) {
        const int32_t m = -static_cast<int32_t>(xr[j + q] == v[j + q]);
        b[j + q] = (di & m) | (b[j + q] & ~m);
      }
    for (; j < J; ++j) {
      const int32_t m = -static_cast<int32_t>(xr[j] == v[j]);
      b[j] = (di & m) | (b[j] & ~m);
    }
  }
  for (int64_t j = 0; j < J; ++j) {
    if (bi[j] == none) {  // the extreme is NaN
      int32_t first = 0;
      while (x[first * ld + j] == x[first * ld + j]) ++first;
      bi[j] = first;
    }
    idx[j] = bi[j];
    vals[j] = x[bi[j] * ld + j];  // the element itself (keeps the sign of a zero)
  }
}

/// vals/idx: (outer, inner) contiguous. First occurrence of the max (min) over D.
template <bool IsMax, class T>
void extreme_over_dim(T* vals, int64_t* idx, const T* x, const Layout3& l) {
  const int64_t D = l.d, I = l.inner;
  if constexpr (std::is_same_v<T, float>) {
    if (I == 1 && D <= kShortRow) {
      const int64_t R = std::max<int64_t>(16, kRowBlock / D), blocks = (l.outer + R - 1) / R;
      parallel_for(0, blocks, std::max<int64_t>(1, 32768 / (R * D)), [&](int64_t b0, int64_t b1) {
        std::vector<float> cols(static_cast<size_t>(R * D));
        std::vector<int32_t> bi(static_cast<size_t>(R));
        for (int64_t b = b0; b < b1; ++b) {
          const int64_t r0 = b * R, n = std::min(l.outer, r0 + R) - r0;
          const float* xb = x + r0 * D;
          for (int64_t r = 0; r < n; ++r)
            for (int64_t d = 0; d < D; ++d) cols[static_cast<size_t>(d * n + r)] = xb[r * D + d];
          extreme_cols_f32<IsMax>(vals + r0, idx + r0, cols.data(), D, n, n, bi.data());
        }
      });
      return;
    }
    if (I > 1) {
      const int64_t chunks = (I + kColChunk - 1) / kColChunk;
      parallel_for(0, l.outer * chunks, std::max<int64_t>(1, 32768 / (D * std::min(I, kColChunk))),
                   [&](int64_t t0, int64_t t1) {
                     std::vector<int32_t> bi(static_cast<size_t>(kColChunk));
                     for (int64_t t = t0; t < t1; ++t) {
                       const int64_t o = t / chunks, j0 = (t % chunks) * kColChunk,
                                     J = std::min(kColChunk, I - j0);
                       extreme_cols_f32<IsMax>(vals + o * I + j0, idx + o * I + j0, x + o * D * I + j0, D, I,
                                               J, bi.data());
                     }
                   });
      return;
    }
  }
  if (I == 1) {
    parallel_for(0, l.outer, std::max<int64_t>(1, 16384 / D), [&](int64_t r0, int64_t r1) {
      for (int64_t r = r0; r < r1; ++r) {
        const T* xr = x + r * D;
        if constexpr (std::is_same_v<T, float>) {
          // Long rows: the SIMD max/min of the row, then the first element equal to it (branch-free scan).
          const KernelTable& k = kernels();
          const float m = IsMax ? k.max(xr, D) : k.min(xr, D);
          int64_t bi = 0;
          if (m != m) {
            for (int64_t i = D; i-- > 0;) bi = xr[i] != xr[i] ? i : bi;
          } else {
            for (int64_t i = D; i-- > 0;) bi = xr[i] == m ? i : bi;
          }
          vals[r] = xr[bi];
          idx[r] = bi;
          continue;
        }
        T best = xr[0];
        int64_t bi = 0;
        for (int64_t i = 1; i < D; ++i)
          if (better<IsMax>(xr[i], best)) {
            best = xr[i];
            bi = i;
          }
        vals[r] = best;
        idx[r] = bi;
      }
    });
    return;
  }
  const int64_t chunks = (I + kColChunk - 1) / kColChunk;
  const int64_t grain = std::max<int64_t>(1, 32768 / (D * std::min(I, kColChunk)));
  parallel_for(0, l.outer * chunks, grain, [&](int64_t t0, int64_t t1) {
    for (int64_t t = t0; t < t1; ++t) {
      const int64_t o = t / chunks, j0 = (t % chunks) * kColChunk, J = std::min(kColChunk, I - j0);
      const T* xb = x + o * D * I + j0;
      T* v = vals + o * I + j0;
      int64_t* ix = idx + o * I + j0;
      for (int64_t j = 0; j < J; ++j) {
        v[j] = xb[j];
        ix[j] = 0;
      }
      for (int64_t d = 1; d < D; ++d) {
        const T* xr = xb + d * I;
        for (int64_t j = 0; j < J; ++j)
          if (better<IsMax>(xr[j], v[j])) {
            v[j] = xr[j];
            ix[j] = d;
          }
      }
    }
  });
}

struct ExtremeDimBackward final : autograd::Node {
  Tensor indices;  // (outer, inner) contiguous i64
  Layout3 layout;
  Shape in_shape;
  std::vector<Tensor> apply(const Tensor& g_in) override {
    Tensor g = contig(g_in);
    Tensor gx = zeros(in_shape, g.dtype());
    detail::visit_float(g.dtype(), name(), [&]<class T>() {
      T* po = gx.data<T>();
      const T* pg = g.data<T>();
      const int64_t* pi = indices.data<int64_t>();
      const int64_t D = layout.d, I = layout.inner, n = layout.outer * I;
      parallel_for(0, n, 16384, [&](int64_t s, int64_t e) {
        for (int64_t k = s; k < e; ++k) {
          const int64_t o = k / I, j = k % I;
          po[(o * D + pi[k]) * I + j] = pg[k];
        }
      });
    });
    return {gx};
  }
  void release_saved() override { indices = Tensor(); }
  const char* name() const override { return "MaxMinBackward"; }
};

template <bool IsMax>
ValuesIndices extreme_dim(const Tensor& x, int64_t dim_in, bool keepdim) {
  const char* name = IsMax ? "max" : "min";
  KG_CHECK(x.dtype() != DType::b8, name, ": bool tensors are not supported");
  const Tensor xs = x.dim() == 0 ? x.reshape({1}) : x;
  const int64_t dim = normalize_dim(dim_in, xs.dim(), name);
  KG_CHECK(xs.size(dim) > 0, name, ": dim ", dim, " of shape ", shape_str(x.shape()), " is empty");
  const Layout3 l = layout_around(xs.shape(), dim);
  Shape kept = xs.shape();
  kept[static_cast<size_t>(dim)] = 1;
  Shape out_shape = kept;
  if (!keepdim) out_shape.erase(out_shape.begin() + dim);
  if (x.dim() == 0) out_shape = {};
  Tensor xc = contig(xs);
  ValuesIndices r{empty(out_shape, x.dtype()), empty(out_shape, DType::i64)};
  detail::visit_dtype(x.dtype(), [&]<class T>() {
    if constexpr (!std::is_same_v<T, bool>)
      extreme_over_dim<IsMax, T>(r.values.data<T>(), r.indices.data<int64_t>(), xc.data<T>(), l);
  });
  autograd::record<ExtremeDimBackward>(r.values, {x}, [&](ExtremeDimBackward& n) {
    n.indices = r.indices;
    n.layout = l;
    n.in_shape = x.shape();
  });
  return r;
}

/// Flat index of the first max (min) of all elements: fixed blocks scanned in parallel, then combined in
/// order so the first occurrence wins regardless of the thread count.
template <bool IsMax, class T>
int64_t extreme_flat(const T* x, int64_t n) {
  constexpr int64_t kBlocks = 64;
  const int64_t nb = std::clamp<int64_t>(n / 16384, 1, kBlocks);
  std::vector<int64_t> best(static_cast<size_t>(nb));
  parallel_for(0, nb, 1, [&](int64_t b0, int64_t b1) {
    for (int64_t b = b0; b < b1; ++b) {
      const int64_t s = n * b / nb, e = n * (b + 1) / nb;
      int64_t bi = s;
      for (int64_t i = s + 1; i < e; ++i)
        if (better<IsMax>(x[i], x[bi])) bi = i;
      best[static_cast<size_t>(b)] = bi;
    }
  });
  int64_t bi = best[0];
  for (int64_t b = 1; b < nb; ++b)
    if (better<IsMax>(x[best[static_cast<size_t>(b)]], x[bi])) bi = best[static_cast<size_t>(b)];
  return bi;
}

struct ExtremeAllBackward final : autograd::Node {
  int64_t flat = 0;
  Shape in_shape;
  std::vector<Tensor> apply(const Tensor& g) override {
    Tensor gx = zeros(in_shape, g.dtype());
    copy_into(gx.reshape({-1}).narrow(0, flat, 1), g.reshape({1}));
    return {gx};
  }
  const char* name() const override { return "MaxMinAllBackward"; }
};

template <bool IsMax>
Tensor extreme_all(const Tensor& x) {
  const char* name = IsMax ? "max" : "min";
  KG_CHECK(x.dtype() != DType::b8, name, ": bool tensors are not supported");
  KG_CHECK(x.numel() > 0, name, ": empty tensor of shape ", shape_str(x.shape()));
  Tensor xc = contig(x);
  Tensor out = empty({}, x.dtype());
  int64_t flat = 0;
  detail::visit_dtype(x.dtype(), [&]<class T>() {
    if constexpr (!std::is_same_v<T, bool>) {
      flat = extreme_flat<IsMax, T>(xc.data<T>(), xc.numel());
      *out.data<T>() = xc.data<T>()[flat];
    }
  });
  autograd::record<ExtremeAllBackward>(out, {x}, [&](ExtremeAllBackward& n) {
    n.flat = flat;
    n.in_shape = x.shape();
  });
  return out;
}

std::vector<int64_t> dims_or_all(const std::vector<int64_t>& dims, int64_t ndim) {
  if (!dims.empty()) return dims;
  std::vector<int64_t> all(static_cast<size_t>(ndim));
  for (int64_t d = 0; d < ndim; ++d) all[static_cast<size_t>(d)] = d;
  return all;
}

int64_t reduced_count(const Tensor& x, const std::vector<int64_t>& dims, const char* op) {
  int64_t n = 1;
  for (int64_t d : dims) n *= x.size(normalize_dim(d, x.dim(), op));
  return n;
}

struct NormBackward final : autograd::Node {
  Tensor x, n_kept;  // detached input and the norm with keepdim shape
  Shape kept_shape;
  double p = 2.0;
  std::vector<Tensor> apply(const Tensor& g_in) override {
    Tensor g = g_in.reshape(kept_shape);
    Tensor zero = zeros({}, x.dtype());
    if (p == 2.0) {
      // d||x|| / dx = x / ||x||; at ||x|| = 0 the subgradient 0 is chosen.
      Tensor scale = where(eq(n_kept, 0.0), zero, div(g, n_kept));
      return {mul(x, scale)};
    }
    if (p == 1.0) return {mul(sign(x), g)};
    // sign(x) |x|^(p-1) / ||x||^(p-1), taken as 0 where x = 0 (covers ||x|| = 0 and p < 1).
    Tensor t = mul(mul(sign(x), pow(div(abs(x), n_kept), p - 1.0)), g);
    return {where(eq(x, 0.0), zero, t)};
  }
  void release_saved() override { x = n_kept = Tensor(); }
  const char* name() const override { return "NormBackward"; }
};

}  // namespace

ValuesIndices max(const Tensor& x, int64_t dim, bool keepdim) { return extreme_dim<true>(x, dim, keepdim); }
ValuesIndices min(const Tensor& x, int64_t dim, bool keepdim) { return extreme_dim<false>(x, dim, keepdim); }
Tensor max(const Tensor& x) { return extreme_all<true>(x); }
Tensor min(const Tensor& x) { return extreme_all<false>(x); }

Tensor argmax(const Tensor& x, int64_t dim, bool keepdim) {
  NoGradGuard g;
  return extreme_dim<true>(x, dim, keepdim).indices;
}
Tensor argmin(const Tensor& x, int64_t dim, bool keepdim) {
  NoGradGuard g;
  return extreme_dim<false>(x, dim, keepdim).indices;
}

Tensor var(const Tensor& x, const std::vector<int64_t>& dims_in, int64_t correction, bool keepdim) {
  detail::visit_float(x.dtype(), "var", []<class T>() {});
  KG_CHECK(correction >= 0, "var: correction must be >= 0, got ", correction);
  const std::vector<int64_t> dims = dims_or_all(dims_in, x.dim());
  const int64_t n = reduced_count(x, dims, "var");
  KG_CHECK(n > 0, "var: reducing over an empty dim of shape ", shape_str(x.shape()));
  // Two passes (mean, then squared deviations) for accuracy; n - correction <= 0 gives inf/NaN as in
  // torch.var.
  Tensor d = sub(x, mean(x, dims, true));
  return div(sum(mul(d, d), dims, keepdim), static_cast<double>(std::max<int64_t>(0, n - correction)));
}

Tensor norm(const Tensor& x, const std::vector<int64_t>& dims_in, double p, bool keepdim) {
  detail::visit_float(x.dtype(), "norm", []<class T>() {});
  KG_CHECK(p > 0 && std::isfinite(p), "norm: p must be positive and finite, got ", p);
  const std::vector<int64_t> dims = dims_or_all(dims_in, x.dim());
  Tensor n_kept;
  {
    NoGradGuard g;
    if (p == 2.0) {
      n_kept = sqrt(sum(mul(x, x), dims, true));
    } else if (p == 1.0) {
      n_kept = sum(abs(x), dims, true);
    } else {
      n_kept = pow(sum(pow(abs(x), p), dims, true), 1.0 / p);
    }
  }
  const Shape kept_shape = n_kept.shape();
  Tensor out = n_kept;
  if (!keepdim) {
    Shape s;
    std::vector<int64_t> nd;
    for (int64_t d : dims) nd.push_back(normalize_dim(d, x.dim(), "norm"));
    for (int64_t d = 0; d < x.dim(); ++d)
      if (std::find(nd.begin(), nd.end(), d) == nd.end()) s.push_back(x.size(d));
    out = n_kept.reshape(s);
  }
  out = out.detach().clone();  // an own tensor: the node saves n_kept, the caller may modify out
  autograd::record<NormBackward>(out, {x}, [&](NormBackward& nb) {
    nb.x = x.detach();
    nb.n_kept = n_kept;
    nb.kept_shape = kept_shape;
    nb.p = p;
  });
  return out;
}

}  // namespace kg

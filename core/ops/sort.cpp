// argsort / sort / topk. Sorting works on "lines" of the contiguous input laid out as (outer, D, inner), one
// line per (outer, inner) pair, lines in parallel.
#include "core/ops/sort.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <vector>

#include "core/ops.h"
#include "core/ops/dispatch.h"
#include "core/parallel.h"

namespace kg {
namespace {

Tensor contig(const Tensor& t) {
  NoGradGuard g;
  return t.contiguous();
}

}  // namespace

namespace {

struct Lines {
  int64_t outer = 1, d = 1, inner = 1;
};

/// NaN-aware orders: NaN is larger than every number (PyTorch's sort/topk convention).
template <class T>
inline bool nan_less(T a, T b) {
  if constexpr (std::is_floating_point_v<T>) {
    if (a != a) return false;
    if (b != b) return true;
  }
  return a < b;
}

/// For every line (o, j) of the contiguous x: fn(line values (contiguous), D, order) fills order[0, out_d),
/// which is copied to the line's place in `out`. Lines in parallel.
template <class T, class Fn>
void for_each_sort_line(const T* x, const Lines& l, int64_t out_d, int64_t* out, Fn fn) {
  const int64_t lines = l.outer * l.inner;
  parallel_for(0, lines, std::max<int64_t>(1, 4096 / std::max<int64_t>(l.d, 1)), [&](int64_t s, int64_t e) {
    std::vector<T> vals(l.inner == 1 ? 0 : static_cast<size_t>(l.d));
    std::vector<int64_t> order(static_cast<size_t>(l.d));
    for (int64_t t = s; t < e; ++t) {
      const int64_t o = t / l.inner, j = t % l.inner;
      const T* base = x + o * l.d * l.inner + j;
      const T* line = base;  // the last dim is read in place; other dims are copied out first
      if (l.inner != 1) {
        for (int64_t i = 0; i < l.d; ++i) vals[static_cast<size_t>(i)] = base[i * l.inner];
        line = vals.data();
      }
      fn(line, l.d, order);
      int64_t* ob = out + o * out_d * l.inner + j;
      for (int64_t i = 0; i < out_d; ++i) ob[i * l.inner] = order[static_cast<size_t>(i)];
    }
  });
}

Lines lines_of(const Tensor& x, int64_t dim) {
  Lines l;
  for (int64_t d = 0; d < dim; ++d) l.outer *= x.size(d);
  l.d = x.size(dim);
  for (int64_t d = dim + 1; d < x.dim(); ++d) l.inner *= x.size(d);
  return l;
}

/// Up to this k, topk keeps a sorted buffer of the best k while scanning the line once: most elements cost
/// one comparison with the current k-th best (k-NN: k = 16 of thousands). Larger k uses std::partial_sort.
constexpr int64_t kStreamTopk = 32;

/// order[0, k) = indices of the k best values of v, best first, ties by lower index.
template <class T>
void topk_line(const T* v, int64_t D, std::vector<int64_t>& order, int64_t k, bool largest) {
  auto better = [largest](T a, T b) { return largest ? nan_less(b, a) : nan_less(a, b); };
  if (k <= kStreamTopk) {
    T best[kStreamTopk];
    int64_t count = 0;
    for (int64_t i = 0; i < D; ++i) {
      const T val = v[i];
      if (count == k && !better(val, best[k - 1])) continue;
      // Insert after every element val does not strictly beat, so equal values keep index order.
      int64_t p = count < k ? count : k - 1;
      for (; p > 0 && better(val, best[p - 1]); --p) {
        best[p] = best[p - 1];
        order[static_cast<size_t>(p)] = order[static_cast<size_t>(p - 1)];
      }
      best[p] = val;
      order[static_cast<size_t>(p)] = i;
      if (count < k) ++count;
    }
    return;
  }
  // A strict total order (ties -> lower index), so the result is deterministic.
  std::iota(order.begin(), order.end(), int64_t{0});
  auto comp = [&](int64_t a, int64_t b) {
    const T va = v[a], vb = v[b];
    if (better(va, vb)) return true;
    if (better(vb, va)) return false;
    return a < b;
  };
  std::partial_sort(order.begin(), order.begin() + k, order.end(), comp);
}

}  // namespace

Tensor argsort(const Tensor& x, int64_t dim_in, bool descending) {
  KG_CHECK(x.dtype() != DType::b8, "argsort: bool tensors are not supported");
  if (x.dim() == 0) return zeros({}, DType::i64);
  const int64_t dim = normalize_dim(dim_in, x.dim(), "argsort");
  const Lines l = lines_of(x, dim);
  Tensor xc = contig(x);
  Tensor out = empty(x.shape(), DType::i64);
  if (x.numel() == 0) return out;
  detail::visit_dtype(x.dtype(), [&]<class T>() {
    if constexpr (!std::is_same_v<T, bool>) {
      for_each_sort_line<T>(xc.data<T>(), l, l.d, out.data<int64_t>(),
                            [&](const T* v, int64_t, std::vector<int64_t>& order) {
                              std::iota(order.begin(), order.end(), int64_t{0});
                              if (descending) {
                                std::stable_sort(order.begin(), order.end(),
                                                 [&](int64_t a, int64_t b) { return nan_less(v[b], v[a]); });
                              } else {
                                std::stable_sort(order.begin(), order.end(),
                                                 [&](int64_t a, int64_t b) { return nan_less(v[a], v[b]); });
                              }
                            });
    }
  });
  return out;
}

ValuesIndices sort(const Tensor& x, int64_t dim, bool descending) {
  Tensor idx = argsort(x, dim, descending);
  if (x.dim() == 0) return {mul(x, 1.0), idx};
  return {gather(x, dim, idx), idx};
}

ValuesIndices topk(const Tensor& x, int64_t k, int64_t dim_in, bool largest) {
  KG_CHECK(x.dtype() != DType::b8, "topk: bool tensors are not supported");
  KG_CHECK(x.dim() >= 1, "topk: x must have at least one dim");
  const int64_t dim = normalize_dim(dim_in, x.dim(), "topk");
  KG_CHECK(k >= 0 && k <= x.size(dim), "topk: k = ", k, " is outside [0, ", x.size(dim), "] for dim ", dim,
           " of shape ", shape_str(x.shape()));
  const Lines l = lines_of(x, dim);
  Shape out_shape = x.shape();
  out_shape[static_cast<size_t>(dim)] = k;
  Tensor xc = contig(x);
  Tensor idx = empty(out_shape, DType::i64);
  if (idx.numel() > 0) {
    detail::visit_dtype(x.dtype(), [&]<class T>() {
      if constexpr (!std::is_same_v<T, bool>) {
        for_each_sort_line<T>(xc.data<T>(), l, k, idx.data<int64_t>(),
                              [&](const T* v, int64_t D, std::vector<int64_t>& order) {
                                topk_line<T>(v, D, order, k, largest);
                              });
      }
    });
  }
  return {gather(x, dim, idx), idx};
}

}  // namespace kg

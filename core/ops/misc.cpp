// cross, dropout / dropout2d, one_hot, argsort / sort / topk. Sorting works on "lines" of the contiguous
// input laid out as (outer, D, inner), one line per (outer, inner) pair, lines in parallel.
#include "core/ops/misc.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <vector>

#include "core/autograd/node.h"
#include "core/ops.h"
#include "core/ops/dispatch.h"
#include "core/parallel.h"
#include "core/random.h"

namespace kg {
namespace {

Tensor contig(const Tensor& t) {
  NoGradGuard g;
  return t.contiguous();
}

}  // namespace

// ---- cross ----

Tensor cross(const Tensor& a, const Tensor& b, int64_t dim_in) {
  KG_CHECK(a.dtype() == b.dtype(), "cross: dtypes differ (", dtype_name(a.dtype()), " vs ",
           dtype_name(b.dtype()), ")");
  detail::visit_float(a.dtype(), "cross", []<class T>() {});
  const Shape shape = broadcast_shapes(a.shape(), b.shape());
  KG_CHECK(!shape.empty(), "cross: inputs must have at least one dim");
  const int64_t dim = normalize_dim(dim_in, static_cast<int64_t>(shape.size()), "cross");
  KG_CHECK(shape[static_cast<size_t>(dim)] == 3, "cross: dim ", dim, " must have size 3, got a of shape ",
           shape_str(a.shape()), " and b of shape ", shape_str(b.shape()));
  const Tensor ae = a.expand(shape), be = b.expand(shape);
  auto c = [&](const Tensor& t, int64_t i) { return t.narrow(dim, i, 1); };
  return cat({sub(mul(c(ae, 1), c(be, 2)), mul(c(ae, 2), c(be, 1))),
              sub(mul(c(ae, 2), c(be, 0)), mul(c(ae, 0), c(be, 2))),
              sub(mul(c(ae, 0), c(be, 1)), mul(c(ae, 1), c(be, 0)))},
             dim);
}

// ---- dropout ----

namespace {

struct DropoutBackward final : autograd::Node {
  Tensor mask;  // 0 or 1/(1-p); x's shape (dropout) or (B, C, 1, ...) (dropout2d)
  std::vector<Tensor> apply(const Tensor& g) override { return {mul(g, mask)}; }
  void release_saved() override { mask = Tensor(); }
  const char* name() const override { return "DropoutBackward"; }
};

Tensor dropout_with_mask_shape(const Tensor& x, double p, bool train, Generator& gen, const Shape& mask_shape,
                               const char* op) {
  KG_CHECK(p >= 0.0 && p <= 1.0, op, ": p must be in [0, 1], got ", p);
  detail::visit_float(x.dtype(), op, []<class T>() {});
  if (!train || p == 0.0) return x;
  Tensor mask = empty(mask_shape, x.dtype());
  const double scale = p == 1.0 ? 0.0 : 1.0 / (1.0 - p);
  detail::visit_float(x.dtype(), op, [&]<class T>() {
    T* pm = mask.data<T>();
    const T s = static_cast<T>(scale);
    for (int64_t i = 0; i < mask.numel(); ++i) pm[i] = gen.uniform() < p ? T(0) : s;
  });
  Tensor out;
  {
    NoGradGuard g;
    out = mul(x, mask);
  }
  autograd::record<DropoutBackward>(out, {x}, [&](DropoutBackward& n) { n.mask = mask; });
  return out;
}

}  // namespace

Tensor dropout(const Tensor& x, double p, bool train, Generator& gen) {
  return dropout_with_mask_shape(x, p, train, gen, x.shape(), "dropout");
}

Tensor dropout2d(const Tensor& x, double p, bool train, Generator& gen) {
  KG_CHECK(x.dim() >= 2, "dropout2d: x must be (B, C, ...) with at least 2 dims, got shape ",
           shape_str(x.shape()));
  Shape ms(static_cast<size_t>(x.dim()), 1);
  ms[0] = x.size(0);
  ms[1] = x.size(1);
  return dropout_with_mask_shape(x, p, train, gen, ms, "dropout2d");
}

// ---- one_hot ----

Tensor one_hot(const Tensor& labels, int64_t num_classes, DType dtype) {
  KG_CHECK(labels.dtype() == DType::i64, "one_hot: labels must be i64, got ", dtype_name(labels.dtype()));
  Tensor lc = contig(labels);
  const int64_t* pl = lc.data<int64_t>();
  const int64_t n = lc.numel();
  if (num_classes == -1) {
    KG_CHECK(n > 0, "one_hot: cannot infer num_classes from an empty labels tensor; pass it");
    num_classes = *std::max_element(pl, pl + n) + 1;
  }
  KG_CHECK(num_classes >= 0, "one_hot: num_classes must be >= 0 or -1, got ", num_classes);
  for (int64_t i = 0; i < n; ++i)
    KG_CHECK(pl[i] >= 0 && pl[i] < num_classes, "one_hot: label ", pl[i], " at flat position ", i,
             " of labels (shape ", shape_str(labels.shape()), ") is outside [0, ", num_classes, ")");
  Shape shape = labels.shape();
  shape.push_back(num_classes);
  Tensor out = zeros(shape, dtype);
  detail::visit_dtype(dtype, [&]<class T>() {
    T* po = out.data<T>();
    for (int64_t i = 0; i < n; ++i) po[i * num_classes + pl[i]] = T(1);
  });
  return out;
}

// ---- sorting ----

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

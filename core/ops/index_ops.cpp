// gather / index_select / scatter_add along a dim, neighbour and point gathers, masked_select / masked_fill,
// one_hot. The dim-wise ops iterate "lines": every coordinate except `dim` fixed, `dim` innermost. Two lines
// never address the same element of the indexed tensor, so lines run in parallel and scatter-add is race
// free.
#include "core/ops/index_ops.h"

#include <algorithm>
#include <array>
#include <climits>
#include <cstring>
#include <vector>

#include "core/autograd/node.h"
#include "core/ops.h"
#include "core/ops/dispatch.h"
#include "core/parallel.h"

namespace kg {
namespace {

using detail::visit_dtype;
using detail::visit_float;

Tensor contig(const Tensor& t) {
  NoGradGuard g;
  return t.contiguous();
}

std::string position_str(int64_t flat, const Shape& shape) {
  Shape pos(shape.size());
  for (size_t d = shape.size(); d-- > 0;) {
    pos[d] = shape[d] > 0 ? flat % shape[d] : 0;
    flat = shape[d] > 0 ? flat / shape[d] : 0;
  }
  return shape_str(pos);
}

/// Throws for the first value of the contiguous i64 `index` outside [0, bound).
void check_range(const Tensor& index, int64_t bound, const char* op, const char* what) {
  const int64_t* p = index.data<int64_t>();
  const int64_t n = index.numel();
  for (int64_t i = 0; i < n; ++i) {
    KG_CHECK(p[i] >= 0 && p[i] < bound, op, ": index value ", p[i], " at position ",
             position_str(i, index.shape()), " of the index (shape ", shape_str(index.shape()),
             ") is out of range for ", what, " of size ", bound);
  }
}

void check_index_tensor(const Tensor& index, const char* op) {
  KG_CHECK(index.dtype() == DType::i64, op, ": index must be an i64 tensor, got ", dtype_name(index.dtype()));
}

/// Calls fn(off) for every line of `ishape` (all dims but `dim`), off[k] = offset of operand k at the line's
/// start (from strides[k], which skip `dim`). Lines run in parallel when `parallel`.
template <int NOps, class Fn>
void for_each_line(const Shape& ishape, int64_t dim, const std::array<const Shape*, NOps>& strides,
                   bool parallel, Fn&& fn) {
  Shape sizes;
  std::array<Shape, NOps> st;
  for (int64_t d = 0; d < static_cast<int64_t>(ishape.size()); ++d) {
    if (d == dim) continue;
    sizes.push_back(ishape[static_cast<size_t>(d)]);
    for (int k = 0; k < NOps; ++k) st[k].push_back((*strides[k])[static_cast<size_t>(d)]);
  }
  const int64_t lines = numel_of(sizes);
  const int64_t len = ishape.empty() ? 1 : ishape[static_cast<size_t>(dim)];
  auto body = [&](int64_t l0, int64_t l1) {
    const size_t nd = sizes.size();
    std::vector<int64_t> idx(nd);
    std::array<int64_t, NOps> off{};
    int64_t rem = l0;
    for (size_t d = nd; d-- > 0;) {
      idx[d] = rem % sizes[d];
      rem /= sizes[d];
      for (int k = 0; k < NOps; ++k) off[k] += idx[d] * st[k][d];
    }
    for (int64_t l = l0; l < l1; ++l) {
      fn(off);
      for (size_t d = nd; d-- > 0;) {
        for (int k = 0; k < NOps; ++k) off[k] += st[k][d];
        if (++idx[d] < sizes[d]) break;
        for (int k = 0; k < NOps; ++k) off[k] -= st[k][d] * sizes[d];
        idx[d] = 0;
      }
    }
  };
  if (lines == 0 || len == 0) return;
  if (parallel) {
    parallel_for(0, lines, std::max<int64_t>(1, 16384 / len), body);
  } else {
    body(0, lines);
  }
}

/// out (index's shape, contiguous) = x gathered along dim.
void gather_into(const Tensor& out, const Tensor& x, int64_t dim, const Tensor& index) {
  const int64_t len = index.dim() == 0 ? 1 : index.size(dim);
  const int64_t si = index.dim() == 0 ? 1 : index.stride(dim), sx = x.dim() == 0 ? 1 : x.stride(dim);
  const int64_t so = out.dim() == 0 ? 1 : out.stride(dim);
  visit_dtype(x.dtype(), [&]<class T>() {
    const T* px = x.data<T>();
    const int64_t* pi = index.data<int64_t>();
    T* po = out.data<T>();
    for_each_line<3>(index.shape(), dim, {&index.strides(), &x.strides(), &out.strides()}, true,
                     [&](const std::array<int64_t, 3>& off) {
                       const int64_t* ii = pi + off[0];
                       const T* xx = px + off[1];
                       T* oo = po + off[2];
                       for (int64_t l = 0; l < len; ++l) oo[l * so] = xx[ii[l * si] * sx];
                     });
  });
}

/// self[... index ...] += src along dim (values already validated). Parallel when self has no aliasing
/// strides.
void scatter_add_into(const Tensor& self, int64_t dim, const Tensor& index, const Tensor& src) {
  const int64_t len = index.dim() == 0 ? 1 : index.size(dim);
  const int64_t si = index.dim() == 0 ? 1 : index.stride(dim), sx = self.dim() == 0 ? 1 : self.stride(dim);
  const int64_t ss = src.dim() == 0 ? 1 : src.stride(dim);
  const bool parallel = self.is_contiguous();  // a zero (expanded) stride could make two lines collide
  visit_dtype(self.dtype(), [&]<class T>() {
    if constexpr (std::is_same_v<T, bool>) {
      KG_FAIL("scatter_add: bool tensors are not supported");
    } else {
      T* px = self.data<T>();
      const int64_t* pi = index.data<int64_t>();
      const T* ps = src.data<T>();
      for_each_line<3>(index.shape(), dim, {&index.strides(), &self.strides(), &src.strides()}, parallel,
                       [&](const std::array<int64_t, 3>& off) {
                         const int64_t* ii = pi + off[0];
                         T* xx = px + off[1];
                         const T* s = ps + off[2];
                         for (int64_t l = 0; l < len; ++l) xx[ii[l * si] * sx] += s[l * ss];
                       });
    }
  });
}

/// Shape checks shared by gather and scatter_add; returns the normalised dim.
int64_t check_dim_index(const Tensor& x, int64_t dim_in, const Tensor& index, const char* op,
                        const char* xname) {
  check_index_tensor(index, op);
  KG_CHECK(index.dim() == x.dim(), op, ": index must have the same number of dims as ", xname, " (", x.dim(),
           "), got index of shape ", shape_str(index.shape()), " for ", xname, " of shape ",
           shape_str(x.shape()));
  const int64_t dim = x.dim() == 0 ? 0 : normalize_dim(dim_in, x.dim(), op);
  for (int64_t d = 0; d < x.dim(); ++d) {
    if (d == dim) continue;
    KG_CHECK(index.size(d) <= x.size(d), op, ": index of shape ", shape_str(index.shape()),
             " is larger than ", xname, " of shape ", shape_str(x.shape()), " in dim ", d, " (only dim ", dim,
             " may differ)");
  }
  return dim;
}

struct GatherBackward final : autograd::Node {
  Tensor index;  // contiguous i64
  int64_t dim = 0;
  Shape in_shape;
  std::vector<Tensor> apply(const Tensor& g) override {
    Tensor gx = zeros(in_shape, g.dtype());
    scatter_add_into(gx, dim, index, contig(g));
    return {gx};
  }
  void release_saved() override { index = Tensor(); }
  const char* name() const override { return "GatherBackward"; }
};

}  // namespace

Tensor gather(const Tensor& x, int64_t dim_in, const Tensor& index_in) {
  const int64_t dim = check_dim_index(x, dim_in, index_in, "gather", "x");
  Tensor index = contig(index_in);
  check_range(index, x.dim() == 0 ? 1 : x.size(dim), "gather", str("dim ", dim, " of x").c_str());
  Tensor out = empty(index.shape(), x.dtype());
  gather_into(out, x, dim, index);
  autograd::record<GatherBackward>(out, {x}, [&](GatherBackward& n) {
    n.index = index;
    n.dim = dim;
    n.in_shape = x.shape();
  });
  return out;
}

// ---- scatter_add ----

namespace {
void check_scatter(const Tensor& self, int64_t dim, const Tensor& index, const Tensor& src, const char* op) {
  KG_CHECK(src.dtype() == self.dtype(), op, ": src is ", dtype_name(src.dtype()), " but self is ",
           dtype_name(self.dtype()));
  KG_CHECK(src.dim() == index.dim(), op, ": src of shape ", shape_str(src.shape()),
           " must have the index's number of dims (index shape ", shape_str(index.shape()), ")");
  for (int64_t d = 0; d < index.dim(); ++d)
    KG_CHECK(index.size(d) <= src.size(d), op, ": index of shape ", shape_str(index.shape()),
             " is larger than src of shape ", shape_str(src.shape()), " in dim ", d);
  check_range(index, self.dim() == 0 ? 1 : self.size(dim), op, str("dim ", dim, " of self").c_str());
}

struct ScatterAddBackward final : autograd::Node {
  Tensor index;
  int64_t dim = 0;
  Shape src_shape;
  std::vector<Tensor> apply(const Tensor& g) override {
    Tensor gs;
    if (needs_grad(1)) {
      Tensor gi = empty(index.shape(), g.dtype());
      gather_into(gi, g, dim, index);
      if (gi.shape() == src_shape) {
        gs = gi;
      } else {
        gs = zeros(src_shape, g.dtype());
        Tensor region = gs;
        for (int64_t d = 0; d < gi.dim(); ++d) region = region.narrow(d, 0, gi.size(d));
        copy_into(region, gi);
      }
    }
    return {needs_grad(0) ? g : Tensor(), gs};
  }
  void release_saved() override { index = Tensor(); }
  const char* name() const override { return "ScatterAddBackward"; }
};
}  // namespace

void scatter_add_(const Tensor& self, int64_t dim_in, const Tensor& index_in, const Tensor& src) {
  KG_CHECK(
      !(GradMode::is_enabled() && self.requires_grad()),
      "scatter_add_: in-place update of a tensor that requires grad while grad mode is on (use scatter_add)");
  const int64_t dim = check_dim_index(self, dim_in, index_in, "scatter_add_", "self");
  Tensor index = contig(index_in);
  check_scatter(self, dim, index, src, "scatter_add_");
  scatter_add_into(self, dim, index, src);
}

Tensor scatter_add(const Tensor& self, int64_t dim_in, const Tensor& index_in, const Tensor& src) {
  const int64_t dim = check_dim_index(self, dim_in, index_in, "scatter_add", "self");
  Tensor index = contig(index_in);
  check_scatter(self, dim, index, src, "scatter_add");
  Tensor out = self.detach().clone();
  scatter_add_into(out, dim, index, src);
  autograd::record<ScatterAddBackward>(out, {self, src}, [&](ScatterAddBackward& n) {
    n.index = index;
    n.dim = dim;
    n.src_shape = src.shape();
  });
  return out;
}

// ---- index_select ----

namespace {

/// Inner elements per work item of the index_select backward when outer is small.
constexpr int64_t kSelectChunk = 2048;

struct IndexSelectBackward final : autograd::Node {
  Tensor index;  // (L,) contiguous i64
  int64_t outer = 1, d = 1, inner = 1;
  Shape in_shape;
  std::vector<Tensor> apply(const Tensor& g_in) override {
    Tensor g = contig(g_in);
    Tensor gx = zeros(in_shape, g.dtype());
    const int64_t L = index.numel();
    const int64_t chunks = (inner + kSelectChunk - 1) / kSelectChunk;
    visit_float(g.dtype(), name(), [&]<class T>() {
      const T* pg = g.data<T>();
      T* po = gx.data<T>();
      const int64_t* pi = index.data<int64_t>();
      // Each (outer, inner chunk) item owns a disjoint slab of gx: no two threads add to the same element.
      const int64_t grain =
          std::max<int64_t>(1, 32768 / std::max<int64_t>(1, L * std::min(inner, kSelectChunk)));
      parallel_for(0, outer * chunks, grain, [&](int64_t t0, int64_t t1) {
        for (int64_t t = t0; t < t1; ++t) {
          const int64_t o = t / chunks, j0 = (t % chunks) * kSelectChunk,
                        J = std::min(kSelectChunk, inner - j0);
          for (int64_t l = 0; l < L; ++l) {
            const T* src = pg + (o * L + l) * inner + j0;
            T* dst = po + (o * d + pi[l]) * inner + j0;
            for (int64_t j = 0; j < J; ++j) dst[j] += src[j];
          }
        }
      });
    });
    return {gx};
  }
  void release_saved() override { index = Tensor(); }
  const char* name() const override { return "IndexSelectBackward"; }
};

}  // namespace

Tensor index_select(const Tensor& x, int64_t dim_in, const Tensor& index_in) {
  check_index_tensor(index_in, "index_select");
  KG_CHECK(index_in.dim() <= 1, "index_select: index must be 1-D, got shape ", shape_str(index_in.shape()));
  KG_CHECK(x.dim() >= 1, "index_select: x must have at least one dim");
  const int64_t dim = normalize_dim(dim_in, x.dim(), "index_select");
  Tensor index = contig(index_in.reshape({-1}));
  check_range(index, x.size(dim), "index_select",
              str("dim ", dim, " of x (shape ", shape_str(x.shape()), ")").c_str());
  int64_t outer = 1, inner = 1;
  for (int64_t d = 0; d < dim; ++d) outer *= x.size(d);
  for (int64_t d = dim + 1; d < x.dim(); ++d) inner *= x.size(d);
  const int64_t D = x.size(dim), L = index.numel();
  Shape out_shape = x.shape();
  out_shape[static_cast<size_t>(dim)] = L;
  Tensor xc = contig(x);
  Tensor out = empty(out_shape, x.dtype());
  const int64_t* pi = index.data<int64_t>();
  const size_t esize = size_of(x.dtype());
  const char* px = static_cast<const char*>(xc.raw_data());
  char* po = static_cast<char*>(out.raw_data());
  parallel_for(0, outer * L, std::max<int64_t>(1, 16384 / std::max<int64_t>(inner, 1)),
               [&](int64_t r0, int64_t r1) {
                 for (int64_t r = r0; r < r1; ++r) {
                   const int64_t o = r / L, l = r % L;
                   std::memcpy(po + static_cast<size_t>(r * inner) * esize,
                               px + static_cast<size_t>((o * D + pi[l]) * inner) * esize,
                               static_cast<size_t>(inner) * esize);
                 }
               });
  autograd::record<IndexSelectBackward>(out, {x}, [&](IndexSelectBackward& n) {
    n.index = index;
    n.outer = outer;
    n.d = D;
    n.inner = inner;
    n.in_shape = x.shape();
  });
  return out;
}

// ---- neighbour / point gathers ----

namespace {

/// Validates idx (B, L) values against N and converts them to a contiguous i32 copy (half the bytes to stream
/// once per feature row).
Tensor to_i32_checked(const Tensor& idx, int64_t N, const char* op) {
  Tensor ic = contig(idx);
  Tensor out = empty(ic.shape(), DType::i32);
  const int64_t* p = ic.data<int64_t>();
  int32_t* q = out.data<int32_t>();
  const int64_t n = ic.numel();
  const uint64_t bound = static_cast<uint64_t>(N);
  bool bad = false;
  for (int64_t i = 0; i < n; ++i) {
    bad |= static_cast<uint64_t>(p[i]) >= bound;  // negative values wrap to huge
    q[i] = static_cast<int32_t>(p[i]);
  }
  if (bad) check_range(ic, N, op, "the point dim N of feats");
  return out;
}

/// out row (b, c) [j] = feats row (b, c) [idx[b, j]] for j < L; rows are contiguous.
template <class T>
void gather_rows(T* out, const T* feats, const int32_t* idx, int64_t B, int64_t C, int64_t N, int64_t L) {
  parallel_for(0, B * C, std::max<int64_t>(1, 16384 / std::max<int64_t>(L, 1)), [&](int64_t r0, int64_t r1) {
    for (int64_t r = r0; r < r1; ++r) {
      const T* f = feats + r * N;
      const int32_t* ix = idx + (r / C) * L;
      T* o = out + r * L;
      for (int64_t j = 0; j < L; ++j) o[j] = f[ix[j]];
    }
  });
}

/// gfeats row (b, c) [n] += g row (b, c) [j] for every j with idx[b, j] = n: a read-modify-write scatter. One
/// thread per row: race free, and the row being accumulated (N values) stays in L1/L2 while g streams
/// through.
template <class T>
void scatter_rows(T* gfeats, const T* g, const int32_t* idx, int64_t B, int64_t C, int64_t N, int64_t L) {
  parallel_for(0, B * C, std::max<int64_t>(1, 16384 / std::max<int64_t>(L, 1)), [&](int64_t r0, int64_t r1) {
    for (int64_t r = r0; r < r1; ++r) {
      T* f = gfeats + r * N;
      std::fill(f, f + N, T(0));  // zeroed here so the pages are first touched by the thread that uses them
      const int32_t* ix = idx + (r / C) * L;
      const T* gr = g + r * L;
      for (int64_t j = 0; j < L; ++j) f[ix[j]] += gr[j];
    }
  });
}

struct GatherRowsBackward final : autograd::Node {
  Tensor idx32;  // (B, L) i32, validated
  int64_t B = 0, C = 0, N = 0, L = 0;
  std::vector<Tensor> apply(const Tensor& g_in) override {
    Tensor g = contig(g_in);
    Tensor gf = empty({B, C, N}, g.dtype());
    visit_float(g.dtype(), name(), [&]<class T>() {
      scatter_rows<T>(gf.data<T>(), g.data<T>(), idx32.data<int32_t>(), B, C, N, L);
    });
    return {gf};
  }
  void release_saved() override { idx32 = Tensor(); }
  const char* name() const override { return "GatherNeighborsBackward"; }
};

Tensor gather_rows_op(const Tensor& feats, const Tensor& idx, Shape out_shape, const char* op) {
  const int64_t B = feats.size(0), C = feats.size(1), N = feats.size(2);
  KG_CHECK(N <= INT32_MAX, op, ": N = ", N, " points is more than the 2^31 - 1 supported");
  Tensor idx32 = to_i32_checked(idx, N, op);
  const int64_t L = idx32.numel() / std::max<int64_t>(B, 1);
  Tensor fc = contig(feats);
  Tensor out = empty(out_shape, feats.dtype());
  visit_dtype(feats.dtype(), [&]<class T>() {
    gather_rows<T>(out.data<T>(), fc.data<T>(), idx32.data<int32_t>(), B, C, N, L);
  });
  autograd::record<GatherRowsBackward>(out, {feats}, [&](GatherRowsBackward& n) {
    n.idx32 = idx32;
    n.B = B;
    n.C = C;
    n.N = N;
    n.L = L;
  });
  return out;
}

}  // namespace

Tensor gather_neighbors(const Tensor& feats, const Tensor& idx) {
  KG_CHECK(feats.dim() == 3, "gather_neighbors: feats must be (B, C, N), got shape ",
           shape_str(feats.shape()));
  KG_CHECK(idx.dim() == 3 && idx.size(0) == feats.size(0),
           "gather_neighbors: idx must be (B, M, K) with B = ", feats.size(0), " (feats ",
           shape_str(feats.shape()), "), got shape ", shape_str(idx.shape()));
  check_index_tensor(idx, "gather_neighbors");
  return gather_rows_op(feats, idx, {feats.size(0), feats.size(1), idx.size(1), idx.size(2)},
                        "gather_neighbors");
}

Tensor gather_points(const Tensor& feats, const Tensor& idx) {
  KG_CHECK(feats.dim() == 3, "gather_points: feats must be (B, C, N), got shape ", shape_str(feats.shape()));
  KG_CHECK(idx.dim() == 2 && idx.size(0) == feats.size(0),
           "gather_points: idx must be (B, M) with B = ", feats.size(0), " (feats ", shape_str(feats.shape()),
           "), got shape ", shape_str(idx.shape()));
  check_index_tensor(idx, "gather_points");
  return gather_rows_op(feats, idx, {feats.size(0), feats.size(1), idx.size(1)}, "gather_points");
}

// ---- masks ----

namespace {
struct MaskedSelectBackward final : autograd::Node {
  Tensor mask;  // contiguous b8 of the broadcast shape
  std::vector<Tensor> apply(const Tensor& g_in) override {
    Tensor g = contig(g_in);
    Tensor gx = zeros(mask.shape(), g.dtype());
    visit_float(g.dtype(), name(), [&]<class T>() {
      const bool* pm = mask.data<bool>();
      const T* pg = g.data<T>();
      T* po = gx.data<T>();
      int64_t k = 0;
      for (int64_t i = 0; i < mask.numel(); ++i)
        if (pm[i]) po[i] = pg[k++];
    });
    return {gx};
  }
  void release_saved() override { mask = Tensor(); }
  const char* name() const override { return "MaskedSelectBackward"; }
};
}  // namespace

Tensor masked_select(const Tensor& x, const Tensor& mask) {
  KG_CHECK(mask.dtype() == DType::b8, "masked_select: mask must be a bool tensor, got ",
           dtype_name(mask.dtype()));
  const Shape shape = broadcast_shapes(x.shape(), mask.shape());
  Tensor m, xc;
  {
    NoGradGuard g;
    m = mask.expand(shape).contiguous();
    xc = x.expand(shape).contiguous();
  }
  const bool* pm = m.data<bool>();
  int64_t count = 0;
  for (int64_t i = 0; i < m.numel(); ++i) count += pm[i] ? 1 : 0;
  Tensor out = empty({count}, x.dtype());
  visit_dtype(x.dtype(), [&]<class T>() {
    const T* px = xc.data<T>();
    T* po = out.data<T>();
    int64_t k = 0;
    for (int64_t i = 0; i < m.numel(); ++i)
      if (pm[i]) po[k++] = px[i];
  });
  autograd::record<MaskedSelectBackward>(out, {x}, [&](MaskedSelectBackward& n) { n.mask = m; });
  return out;
}

Tensor masked_fill(const Tensor& x, const Tensor& mask, double value) {
  KG_CHECK(mask.dtype() == DType::b8, "masked_fill: mask must be a bool tensor, got ",
           dtype_name(mask.dtype()));
  KG_CHECK(broadcastable_to(mask.shape(), x.shape()), "masked_fill: mask of shape ", shape_str(mask.shape()),
           " does not broadcast to x of shape ", shape_str(x.shape()));
  return where(mask, scalar_tensor(value, x.dtype()), x);
}

// ---- one_hot ----

Tensor one_hot(const Tensor& labels, int64_t num_classes, DType dtype) {
  KG_CHECK(labels.dtype() == DType::i64, "one_hot: labels must be i64, got ", dtype_name(labels.dtype()));
  Tensor lc = labels.contiguous();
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

}  // namespace kg

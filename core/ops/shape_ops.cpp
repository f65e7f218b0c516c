// Views (share storage, record a backward that maps the gradient back) and cat/stack/split.
#include "core/ops/shape_ops.h"

#include <numeric>
#include <optional>

#include "core/autograd/node.h"
#include "core/ops.h"

namespace kg {
namespace {

Tensor make_view(const Tensor& base, Shape shape, Shape strides, int64_t offset) {
  auto impl = std::make_shared<TensorImpl>();
  impl->storage = base.impl().storage;
  impl->dtype = base.dtype();
  impl->shape = std::move(shape);
  impl->strides = std::move(strides);
  impl->offset = offset;
  return Tensor(std::move(impl));
}

/// Strides for viewing (shape, strides) as new_shape without a copy, or empty when impossible
/// (the same rule as torch's computeStride: each group of merged/split dims must be contiguous in itself).
std::optional<Shape> view_strides(const Shape& old_shape, const Shape& old_strides, const Shape& new_shape) {
  if (numel_of(old_shape) == 0) return contiguous_strides(new_shape);
  {
    int64_t expect = 1;
    bool contiguous = true;
    for (size_t i = old_shape.size(); i-- > 0 && contiguous;) {
      if (old_shape[i] == 1) continue;
      contiguous = old_strides[i] == expect;
      expect *= old_shape[i];
    }
    if (contiguous) return contiguous_strides(new_shape);
  }
  Shape out(new_shape.size());
  int64_t view_d = static_cast<int64_t>(new_shape.size()) - 1;
  int64_t chunk_base_stride = old_strides.empty() ? 1 : old_strides.back();
  int64_t tensor_numel = 1, view_numel = 1;
  for (int64_t d = static_cast<int64_t>(old_shape.size()) - 1; d >= 0; --d) {
    tensor_numel *= old_shape[static_cast<size_t>(d)];
    if (d == 0 || (old_shape[static_cast<size_t>(d - 1)] != 1 &&
                   old_strides[static_cast<size_t>(d - 1)] != tensor_numel * chunk_base_stride)) {
      while (view_d >= 0 && (view_numel < tensor_numel || new_shape[static_cast<size_t>(view_d)] == 1)) {
        out[static_cast<size_t>(view_d)] = view_numel * chunk_base_stride;
        view_numel *= new_shape[static_cast<size_t>(view_d)];
        --view_d;
      }
      if (view_numel != tensor_numel) return std::nullopt;
      if (d > 0) {
        chunk_base_stride = old_strides[static_cast<size_t>(d - 1)];
        tensor_numel = 1;
        view_numel = 1;
      }
    }
  }
  if (view_d != -1) return std::nullopt;
  return out;
}

Shape infer_shape(const Shape& shape, int64_t numel, const char* op) {
  Shape s = shape;
  int64_t known = 1, infer = -1;
  for (size_t i = 0; i < s.size(); ++i) {
    if (s[i] == -1) {
      KG_CHECK(infer < 0, op, ": only one size may be -1 in ", shape_str(shape));
      infer = static_cast<int64_t>(i);
    } else {
      KG_CHECK(s[i] >= 0, op, ": negative size in ", shape_str(shape));
      known *= s[i];
    }
  }
  if (infer >= 0) {
    KG_CHECK(known != 0 && numel % known == 0, op, ": cannot infer -1 in ", shape_str(shape), " for ", numel,
             " elements");
    s[static_cast<size_t>(infer)] = numel / known;
  }
  KG_CHECK(numel_of(s) == numel, op, ": shape ", shape_str(shape), " is invalid for ", numel, " elements");
  return s;
}

struct ReshapeBackward final : autograd::Node {
  Shape in_shape;
  std::vector<Tensor> apply(const Tensor& g) override { return {g.reshape(in_shape)}; }
  const char* name() const override { return "ViewBackward"; }
};
struct PermuteBackward final : autograd::Node {
  std::vector<int64_t> inverse;
  std::vector<Tensor> apply(const Tensor& g) override { return {g.permute(inverse)}; }
  const char* name() const override { return "PermuteBackward"; }
};
struct SliceBackward final : autograd::Node {
  Shape in_shape;
  int64_t dim = 0, start = 0, end = 0, step = 1;
  std::vector<Tensor> apply(const Tensor& g) override {
    Tensor gx = zeros(in_shape, g.dtype());
    copy_into(gx.slice(dim, start, end, step), g);
    return {gx};
  }
  const char* name() const override { return "SliceBackward"; }
};
struct SelectBackward final : autograd::Node {
  Shape in_shape;
  int64_t dim = 0, index = 0;
  std::vector<Tensor> apply(const Tensor& g) override {
    Tensor gx = zeros(in_shape, g.dtype());
    copy_into(gx.select(dim, index), g);
    return {gx};
  }
  const char* name() const override { return "SelectBackward"; }
};
struct ExpandBackward final : autograd::Node {
  std::vector<Tensor> apply(const Tensor& g) override { return {g}; }  // the engine's sum_to reduces it
  const char* name() const override { return "ExpandBackward"; }
};

}  // namespace

Tensor Tensor::view(const Shape& shape_in) const {
  const Shape s = infer_shape(shape_in, numel(), "view");
  auto st = view_strides(shape(), strides(), s);
  KG_CHECK(st.has_value(), "view: cannot view a tensor of shape ", shape_str(shape()), " and strides ",
           shape_str(strides()), " as ", shape_str(s), " without a copy (use reshape)");
  Tensor out = make_view(*this, s, *st, offset());
  autograd::record<ReshapeBackward>(out, {*this}, [&](ReshapeBackward& n) { n.in_shape = shape(); });
  return out;
}

Tensor Tensor::reshape(const Shape& shape_in) const {
  const Shape s = infer_shape(shape_in, numel(), "reshape");
  if (view_strides(shape(), strides(), s)) return view(s);
  return contiguous().view(s);
}

Tensor Tensor::flatten(int64_t start_dim, int64_t end_dim) const {
  if (dim() == 0) return reshape({1});
  const int64_t a = normalize_dim(start_dim, dim(), "flatten"), b = normalize_dim(end_dim, dim(), "flatten");
  KG_CHECK(a <= b, "flatten: start_dim ", start_dim, " after end_dim ", end_dim);
  Shape s;
  for (int64_t d = 0; d < a; ++d) s.push_back(size(d));
  int64_t m = 1;
  for (int64_t d = a; d <= b; ++d) m *= size(d);
  s.push_back(m);
  for (int64_t d = b + 1; d < dim(); ++d) s.push_back(size(d));
  return reshape(s);
}

Tensor Tensor::permute(const std::vector<int64_t>& dims) const {
  KG_CHECK(static_cast<int64_t>(dims.size()) == dim(), "permute: ", dims.size(), " dims given for a ", dim(),
           "-d tensor");
  Shape s(dims.size()), st(dims.size());
  std::vector<int64_t> inverse(dims.size(), -1);
  for (size_t i = 0; i < dims.size(); ++i) {
    const int64_t d = normalize_dim(dims[i], dim(), "permute");
    KG_CHECK(inverse[static_cast<size_t>(d)] < 0, "permute: dim ", d, " repeated");
    inverse[static_cast<size_t>(d)] = static_cast<int64_t>(i);
    s[i] = shape()[static_cast<size_t>(d)];
    st[i] = strides()[static_cast<size_t>(d)];
  }
  Tensor out = make_view(*this, s, st, offset());
  autograd::record<PermuteBackward>(out, {*this}, [&](PermuteBackward& n) { n.inverse = inverse; });
  return out;
}

Tensor Tensor::transpose(int64_t d0, int64_t d1) const {
  std::vector<int64_t> p(static_cast<size_t>(dim()));
  std::iota(p.begin(), p.end(), 0);
  std::swap(p[static_cast<size_t>(normalize_dim(d0, dim(), "transpose"))],
            p[static_cast<size_t>(normalize_dim(d1, dim(), "transpose"))]);
  return permute(p);
}

Tensor Tensor::slice(int64_t d_in, int64_t start, int64_t end, int64_t step) const {
  const int64_t d = normalize_dim(d_in, dim(), "slice");
  KG_CHECK(step >= 1, "slice: step must be >= 1, got ", step);
  const int64_t n = size(d);
  if (start < 0) start += n;
  if (end < 0) end += n;
  start = std::clamp<int64_t>(start, 0, n);
  end = std::clamp<int64_t>(end, start, n);
  Shape s = shape(), st = strides();
  s[static_cast<size_t>(d)] = (end - start + step - 1) / step;
  st[static_cast<size_t>(d)] *= step;
  Tensor out = make_view(*this, s, st, offset() + start * strides()[static_cast<size_t>(d)]);
  autograd::record<SliceBackward>(out, {*this}, [&](SliceBackward& node) {
    node.in_shape = shape();
    node.dim = d;
    node.start = start;
    node.end = end;
    node.step = step;
  });
  return out;
}

Tensor Tensor::select(int64_t d_in, int64_t i) const {
  const int64_t d = normalize_dim(d_in, dim(), "select");
  const int64_t n = size(d);
  KG_CHECK(i >= -n && i < n, "select: index ", i, " out of range for dim ", d, " of size ", n);
  if (i < 0) i += n;
  Shape s = shape(), st = strides();
  s.erase(s.begin() + d);
  st.erase(st.begin() + d);
  Tensor out = make_view(*this, s, st, offset() + i * strides()[static_cast<size_t>(d)]);
  autograd::record<SelectBackward>(out, {*this}, [&](SelectBackward& node) {
    node.in_shape = shape();
    node.dim = d;
    node.index = i;
  });
  return out;
}

Tensor Tensor::expand(const Shape& shape_in) const {
  KG_CHECK(shape_in.size() >= shape().size(), "expand: target ", shape_str(shape_in), " has fewer dims than ",
           shape_str(shape()));
  const size_t lead = shape_in.size() - shape().size();
  Shape s(shape_in.size()), st(shape_in.size(), 0);
  for (size_t i = 0; i < shape_in.size(); ++i) {
    if (i < lead) {
      KG_CHECK(shape_in[i] >= 0, "expand: -1 is not allowed for a new leading dim in ", shape_str(shape_in));
      s[i] = shape_in[i];
      continue;
    }
    const int64_t cur = shape()[i - lead];
    const int64_t want = shape_in[i] == -1 ? cur : shape_in[i];
    KG_CHECK(cur == want || cur == 1, "expand: cannot expand ", shape_str(shape()), " to ",
             shape_str(shape_in));
    s[i] = want;
    st[i] = (cur == want) ? strides()[i - lead] : 0;
  }
  if (s == shape()) return *this;
  Tensor out = make_view(*this, s, st, offset());
  autograd::record<ExpandBackward>(out, {*this});
  return out;
}

Tensor Tensor::squeeze(int64_t d_in) const {
  const int64_t d = normalize_dim(d_in, dim(), "squeeze");
  if (size(d) != 1) return *this;
  Shape s = shape();
  s.erase(s.begin() + d);
  return reshape(s);
}

Tensor Tensor::squeeze() const {
  Shape s;
  for (int64_t v : shape())
    if (v != 1) s.push_back(v);
  return reshape(s);
}

Tensor Tensor::unsqueeze(int64_t d_in) const {
  const int64_t d = normalize_dim(d_in, dim() + 1, "unsqueeze");
  Shape s = shape();
  s.insert(s.begin() + d, 1);
  return reshape(s);
}

// ---- cat / stack / split ----

namespace {
struct CatBackward final : autograd::Node {
  int64_t dim = 0;
  std::vector<int64_t> sizes;
  std::vector<Tensor> apply(const Tensor& g) override {
    std::vector<Tensor> out;
    int64_t start = 0;
    for (size_t i = 0; i < sizes.size(); ++i) {
      out.push_back(needs_grad(i) ? g.slice(dim, start, start + sizes[i]) : Tensor());
      start += sizes[i];
    }
    return out;
  }
  const char* name() const override { return "CatBackward"; }
};
}  // namespace

Tensor cat(const std::vector<Tensor>& ts, int64_t dim_in) {
  KG_CHECK(!ts.empty(), "cat: no tensors given");
  const Tensor& t0 = ts[0];
  const int64_t d = normalize_dim(dim_in, t0.dim(), "cat");
  Shape s = t0.shape();
  int64_t total = 0;
  std::vector<int64_t> sizes;
  for (size_t i = 0; i < ts.size(); ++i) {
    const Tensor& t = ts[i];
    KG_CHECK(t.dtype() == t0.dtype(), "cat: tensor ", i, " has dtype ", dtype_name(t.dtype()),
             ", tensor 0 has ", dtype_name(t0.dtype()));
    KG_CHECK(t.dim() == t0.dim(), "cat: tensor ", i, " has shape ", shape_str(t.shape()), ", tensor 0 has ",
             shape_str(t0.shape()));
    for (int64_t k = 0; k < t.dim(); ++k)
      KG_CHECK(k == d || t.size(k) == t0.size(k), "cat: tensor ", i, " has shape ", shape_str(t.shape()),
               ", expected ", shape_str(t0.shape()), " except in dim ", d);
    sizes.push_back(t.size(d));
    total += t.size(d);
  }
  s[static_cast<size_t>(d)] = total;
  Tensor out = empty(s, t0.dtype());
  int64_t start = 0;
  for (size_t i = 0; i < ts.size(); ++i) {
    if (sizes[i] > 0) copy_into(out.detach().slice(d, start, start + sizes[i]), ts[i]);
    start += sizes[i];
  }
  autograd::record<CatBackward>(out, ts, [&](CatBackward& n) {
    n.dim = d;
    n.sizes = sizes;
  });
  return out;
}

Tensor stack(const std::vector<Tensor>& ts, int64_t dim_in) {
  KG_CHECK(!ts.empty(), "stack: no tensors given");
  const int64_t d = normalize_dim(dim_in, ts[0].dim() + 1, "stack");
  std::vector<Tensor> us;
  for (size_t i = 0; i < ts.size(); ++i) {
    KG_CHECK(ts[i].shape() == ts[0].shape(), "stack: tensor ", i, " has shape ", shape_str(ts[i].shape()),
             ", tensor 0 has ", shape_str(ts[0].shape()));
    us.push_back(ts[i].unsqueeze(d));
  }
  return cat(us, d);
}

std::vector<Tensor> split(const Tensor& x, const std::vector<int64_t>& sizes, int64_t dim_in) {
  const int64_t d = normalize_dim(dim_in, x.dim(), "split");
  const int64_t total = std::accumulate(sizes.begin(), sizes.end(), int64_t{0});
  KG_CHECK(total == x.size(d), "split: sizes sum to ", total, " but dim ", d, " has size ", x.size(d));
  std::vector<Tensor> out;
  int64_t start = 0;
  for (int64_t s : sizes) {
    out.push_back(x.slice(d, start, start + s));
    start += s;
  }
  return out;
}

std::vector<Tensor> chunk(const Tensor& x, int64_t chunks, int64_t dim_in) {
  KG_CHECK(chunks >= 1, "chunk: chunks must be >= 1");
  const int64_t d = normalize_dim(dim_in, x.dim(), "chunk");
  const int64_t n = x.size(d), each = (n + chunks - 1) / chunks;
  std::vector<int64_t> sizes;
  for (int64_t s = 0; s < n; s += each) sizes.push_back(std::min(each, n - s));
  return split(x, sizes, d);
}

}  // namespace kg

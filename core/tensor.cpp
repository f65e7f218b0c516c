// Tensor handle basics: accessors, printing, creation, strided copies, dtype conversion and the
// autograd entry points. Views live in core/ops/shape_ops.cpp.
#include "core/tensor.h"

#include <cstring>
#include <iomanip>
#include <sstream>
#include <type_traits>

#include "core/autograd/engine.h"
#include "core/autograd/node.h"
#include "core/ops/dispatch.h"
#include "core/ops/strided.h"
#include "core/random.h"

namespace kg {

int64_t Tensor::size(int64_t d) const {
  return shape()[static_cast<size_t>(normalize_dim(d, dim(), "size"))];
}
int64_t Tensor::stride(int64_t d) const {
  return strides()[static_cast<size_t>(normalize_dim(d, dim(), "stride"))];
}

bool Tensor::is_contiguous() const {
  int64_t expect = 1;
  for (size_t i = shape().size(); i-- > 0;) {
    if (shape()[i] == 1) continue;
    if (strides()[i] != expect) return false;
    expect *= shape()[i];
  }
  return true;
}

double Tensor::item() const {
  KG_CHECK(numel() == 1, "item(): expected a one-element tensor, got shape ", shape_str(shape()));
  return detail::visit_dtype(dtype(), [&]<class T>() { return static_cast<double>(*data<T>()); });
}

template <typename T>
std::vector<T> Tensor::to_vector() const {
  Tensor c = contiguous();
  std::vector<T> out(static_cast<size_t>(numel()));
  detail::visit_dtype(dtype(), [&]<class S>() {
    const S* p = c.data<S>();
    for (size_t i = 0; i < out.size(); ++i) out[i] = static_cast<T>(p[i]);
  });
  return out;
}
template std::vector<float> Tensor::to_vector<float>() const;
template std::vector<double> Tensor::to_vector<double>() const;
template std::vector<int64_t> Tensor::to_vector<int64_t>() const;
template std::vector<int32_t> Tensor::to_vector<int32_t>() const;
template std::vector<uint8_t> Tensor::to_vector<uint8_t>() const;

std::string Tensor::to_string(int64_t max_elems) const {
  if (!defined()) return "Tensor(undefined)";
  std::ostringstream os;
  os << "Tensor(" << dtype_name(dtype()) << ", " << shape_str(shape());
  if (requires_grad()) os << ", requires_grad";
  os << ") [";
  std::vector<double> v = to_vector<double>();
  for (int64_t i = 0; i < std::min<int64_t>(max_elems, numel()); ++i)
    os << (i ? ", " : "") << std::setprecision(6) << v[i];
  if (numel() > max_elems) os << ", ...";
  os << "]";
  return os.str();
}

// ---- creation ----

Tensor empty(const Shape& shape, DType dtype) {
  for (int64_t s : shape) KG_CHECK(s >= 0, "empty: negative size in shape ", shape_str(shape));
  auto impl = std::make_shared<TensorImpl>();
  impl->storage = std::make_shared<Storage>(static_cast<size_t>(numel_of(shape)) * size_of(dtype));
  impl->dtype = dtype;
  impl->shape = shape;
  impl->strides = contiguous_strides(shape);
  return Tensor(std::move(impl));
}

Tensor full(const Shape& shape, double value, DType dtype) {
  Tensor t = empty(shape, dtype);
  detail::visit_dtype(dtype, [&]<class T>() {
    T* p = t.data<T>();
    const T v = static_cast<T>(value);
    const int64_t n = t.numel();
    parallel_for(0, n, 65536, [&](int64_t b, int64_t e) { std::fill(p + b, p + e, v); });
  });
  return t;
}
Tensor zeros(const Shape& shape, DType dtype) {
  Tensor t = empty(shape, dtype);
  std::memset(t.raw_data(), 0, static_cast<size_t>(t.numel()) * size_of(dtype));
  return t;
}
Tensor ones(const Shape& shape, DType dtype) { return full(shape, 1.0, dtype); }
Tensor empty_like(const Tensor& t) { return empty(t.shape(), t.dtype()); }
Tensor zeros_like(const Tensor& t) { return zeros(t.shape(), t.dtype()); }
Tensor ones_like(const Tensor& t) { return ones(t.shape(), t.dtype()); }
Tensor scalar_tensor(double v, DType dtype) { return full({}, v, dtype); }

Tensor arange(int64_t n, DType dtype) {
  Tensor t = empty({n}, dtype);
  detail::visit_dtype(dtype, [&]<class T>() {
    T* p = t.data<T>();
    for (int64_t i = 0; i < n; ++i) p[i] = static_cast<T>(i);
  });
  return t;
}

template <typename T>
Tensor from_vector(const std::vector<T>& values, const Shape& shape) {
  KG_CHECK(static_cast<int64_t>(values.size()) == numel_of(shape), "from_vector: ", values.size(),
           " values for shape ", shape_str(shape), " (", numel_of(shape), " elements)");
  Tensor t = empty(shape, dtype_of<T>());
  if (!values.empty()) std::memcpy(t.raw_data(), values.data(), values.size() * sizeof(T));
  return t;
}
template Tensor from_vector<float>(const std::vector<float>&, const Shape&);
template Tensor from_vector<double>(const std::vector<double>&, const Shape&);
template Tensor from_vector<int64_t>(const std::vector<int64_t>&, const Shape&);
template Tensor from_vector<int32_t>(const std::vector<int32_t>&, const Shape&);
template Tensor from_vector<uint8_t>(const std::vector<uint8_t>&, const Shape&);
Tensor from_vector(std::initializer_list<float> values, const Shape& shape) {
  return from_vector(std::vector<float>(values), shape);
}

Tensor from_blob(void* data, const Shape& shape, DType dtype, std::function<void(void*)> deleter) {
  auto impl = std::make_shared<TensorImpl>();
  impl->storage = std::make_shared<Storage>(data, static_cast<size_t>(numel_of(shape)) * size_of(dtype),
                                            std::move(deleter));
  impl->dtype = dtype;
  impl->shape = shape;
  impl->strides = contiguous_strides(shape);
  return Tensor(std::move(impl));
}

Tensor rand(const Shape& shape, Generator& gen, double lo, double hi, DType dtype) {
  Tensor t = empty(shape, dtype);
  detail::visit_float(dtype, "rand", [&]<class T>() {
    T* p = t.data<T>();
    for (int64_t i = 0; i < t.numel(); ++i) p[i] = static_cast<T>(gen.uniform(lo, hi));
  });
  return t;
}

Tensor randn(const Shape& shape, Generator& gen, double mean, double stddev, DType dtype) {
  Tensor t = empty(shape, dtype);
  detail::visit_float(dtype, "randn", [&]<class T>() {
    T* p = t.data<T>();
    for (int64_t i = 0; i < t.numel(); ++i) p[i] = static_cast<T>(gen.normal(mean, stddev));
  });
  return t;
}

Tensor randperm(int64_t n, Generator& gen) {
  Tensor t = arange(n, DType::i64);
  int64_t* p = t.data<int64_t>();
  shuffle(p, p + n, gen);
  return t;
}

// ---- copies ----

void copy_into(const Tensor& dst, const Tensor& src) {
  KG_CHECK(dst.shape() == src.shape(), "copy_into: destination shape ", shape_str(dst.shape()),
           " differs from source shape ", shape_str(src.shape()));
  if (dst.numel() == 0) return;
  if (dst.dtype() == src.dtype() && dst.is_contiguous() && src.is_contiguous()) {
    const size_t es = size_of(dst.dtype());
    char* d = static_cast<char*>(dst.raw_data());
    const char* s = static_cast<const char*>(src.raw_data());
    parallel_for(0, dst.numel(), 1 << 16, [&](int64_t b, int64_t e) {
      std::memcpy(d + b * static_cast<int64_t>(es), s + b * static_cast<int64_t>(es),
                  static_cast<size_t>(e - b) * es);
    });
    return;
  }
  detail::StridedLoop<2> loop(dst.shape(), {&dst.strides(), &src.strides()});
  detail::visit_dtype(dst.dtype(), [&]<class D>() {
    detail::visit_dtype(src.dtype(), [&]<class S>() {
      D* d = dst.data<D>();
      const S* s = src.data<S>();
      loop.run([&](const std::array<int64_t, 2>& off, const std::array<int64_t, 2>& st, int64_t len) {
        D* dp = d + off[0];
        const S* sp = s + off[1];
        if (st[0] == 1 && st[1] == 1) {
          // memcpy for rows of one dtype (cat, slices): in 20 training steps of the synthetic preset these
          // row copies took 0.29-0.34 s with the element loop and 0.25-0.26 s with memcpy.
          if constexpr (std::is_same_v<D, S>)
            std::memcpy(dp, sp, sizeof(D) * static_cast<size_t>(len));
          else
            for (int64_t i = 0; i < len; ++i) dp[i] = static_cast<D>(sp[i]);
        } else if (st[0] == 1 && st[1] == 0) {
          std::fill(dp, dp + len, static_cast<D>(*sp));  // a broadcast (expanded) source row
        } else {
          for (int64_t i = 0; i < len; ++i) dp[i * st[0]] = static_cast<D>(sp[i * st[1]]);
        }
      });
    });
  });
}

namespace {

// Backward of contiguous()/clone(): the identity.
struct CopyBackward final : autograd::Node {
  std::vector<Tensor> apply(const Tensor& g) override { return {g}; }
  const char* name() const override { return "CopyBackward"; }
};

// Backward of to(dtype): convert the gradient back (the engine also converts, this keeps it explicit).
struct ToBackward final : autograd::Node {
  DType from = DType::f32;
  std::vector<Tensor> apply(const Tensor& g) override { return {g.to(from)}; }
  const char* name() const override { return "ToBackward"; }
};

}  // namespace

Tensor Tensor::contiguous() const {
  if (is_contiguous()) return *this;
  return clone();
}

Tensor Tensor::clone() const {
  Tensor out = empty(shape(), dtype());
  copy_into(out, *this);
  autograd::record<CopyBackward>(out, {*this});
  return out;
}

Tensor Tensor::to(DType t) const {
  if (t == dtype()) return *this;
  Tensor out = empty(shape(), t);
  copy_into(out, *this);
  if (is_floating(t) && is_floating(dtype())) {
    autograd::record<ToBackward>(out, {*this}, [&](ToBackward& n) { n.from = dtype(); });
  }
  return out;
}

// ---- autograd entry points ----

bool Tensor::requires_grad() const { return impl().requires_grad || impl().grad_fn != nullptr; }

Tensor& Tensor::set_requires_grad(bool on) {
  KG_CHECK(is_leaf(), "set_requires_grad: only leaf tensors can be marked (this one was computed by ",
           "an op and gets its requirement from its inputs)");
  KG_CHECK(!on || is_floating(dtype()), "set_requires_grad: only f32/f64 tensors can require grad, got ",
           dtype_name(dtype()));
  impl().requires_grad = on;
  return *this;
}

void Tensor::set_grad(const Tensor& g) {
  if (!g.defined()) {
    impl().grad.reset();
    return;
  }
  KG_CHECK(g.shape() == shape(), "set_grad: gradient shape ", shape_str(g.shape()), " differs from ",
           shape_str(shape()));
  impl().grad = g.impl_ptr();
}

void Tensor::retain_grad() {
  KG_CHECK(requires_grad(), "retain_grad() on a tensor that does not require grad");
  if (is_leaf()) return;
  impl().retains_grad = true;
  grad_fn()->retained_output = impl_ptr();
}

void Tensor::backward(const Tensor& grad, bool retain_graph) const {
  autograd::run_backward(*this, grad, retain_graph);
}

Tensor Tensor::detach() const {
  auto impl2 = std::make_shared<TensorImpl>();
  impl2->storage = impl().storage;
  impl2->dtype = impl().dtype;
  impl2->shape = impl().shape;
  impl2->strides = impl().strides;
  impl2->offset = impl().offset;
  return Tensor(std::move(impl2));
}

}  // namespace kg

// Tensor: a shared handle to (storage, dtype, shape, strides, offset) plus autograd state.
//
// Copies of a Tensor share one TensorImpl (like torch::Tensor): t2 = t aliases t. Views (view, permute,
// transpose, slice, expand, squeeze, unsqueeze, select) share storage with their base and record a backward
// node, so gradients flow through them. Ops in core/ops/ read any strides and make inputs contiguous where
// their kernels need it. See core/ops.h for the ops; this header holds the handle, views and autograd entry
// points.
#pragma once

#include <cstdint>
#include <initializer_list>
#include <memory>
#include <string>
#include <vector>

#include "core/check.h"
#include "core/dtype.h"
#include "core/shape.h"
#include "core/storage.h"

namespace kg {

namespace autograd {
class Node;
}

struct TensorImpl {
  std::shared_ptr<Storage> storage;
  DType dtype = DType::f32;
  Shape shape;
  Shape strides;       // in elements
  int64_t offset = 0;  // in elements
  // Autograd. A leaf that requires grad has requires_grad set and no grad_fn; a non-leaf result of an op on
  // such tensors has grad_fn set. `grad` is filled by backward() for leaves (and for non-leaves that
  // retain_grad()).
  bool requires_grad = false;
  bool retains_grad = false;
  std::shared_ptr<autograd::Node> grad_fn;
  std::shared_ptr<TensorImpl> grad;
};

class Tensor {
 public:
  Tensor() = default;  // undefined
  explicit Tensor(std::shared_ptr<TensorImpl> impl) : impl_(std::move(impl)) {}

  bool defined() const { return impl_ != nullptr; }
  DType dtype() const { return impl().dtype; }
  const Shape& shape() const { return impl().shape; }
  const Shape& strides() const { return impl().strides; }
  int64_t offset() const { return impl().offset; }
  int64_t dim() const { return static_cast<int64_t>(impl().shape.size()); }
  /// Size of dim d (negative d counts from the end).
  int64_t size(int64_t d) const;
  int64_t stride(int64_t d) const;
  int64_t numel() const { return numel_of(impl().shape); }
  bool is_contiguous() const;
  std::string to_string(int64_t max_elems = 32) const;

  /// Pointer to the first element (at offset). Throws kg::Error if T does not match dtype().
  template <typename T>
  T* data() const {
    KG_CHECK(dtype_of<T>() == dtype(), "Tensor::data<", dtype_name(dtype_of<T>()), ">() on a ",
             dtype_name(dtype()), " tensor");
    return static_cast<T*>(impl().storage->data()) + impl().offset;
  }
  void* raw_data() const {
    return static_cast<char*>(impl().storage->data()) +
           impl().offset * static_cast<int64_t>(size_of(dtype()));
  }
  /// The single element of a one-element tensor, converted to double.
  double item() const;
  template <typename T>
  T item() const {
    return static_cast<T>(item());
  }
  /// Copies the elements out in row-major order, converted to T.
  template <typename T>
  std::vector<T> to_vector() const;

  // ---- views (share storage; differentiable) ----
  /// Same elements in a new shape; one size may be -1. Requires a compatible layout (throws otherwise:
  /// use reshape()).
  Tensor view(const Shape& shape) const;
  /// view() when the layout allows it, else a contiguous copy.
  Tensor reshape(const Shape& shape) const;
  Tensor flatten(int64_t start_dim = 0, int64_t end_dim = -1) const;
  Tensor permute(const std::vector<int64_t>& dims) const;
  Tensor transpose(int64_t d0, int64_t d1) const;
  /// Elements start, start+step, ... < end along dim (end clamped to the size; negative start/end count from
  /// the end).
  Tensor slice(int64_t dim, int64_t start, int64_t end, int64_t step = 1) const;
  Tensor narrow(int64_t dim, int64_t start, int64_t length) const {
    return slice(dim, start, start + length);
  }
  /// Drops dim by indexing it at i.
  Tensor select(int64_t dim, int64_t i) const;
  /// Broadcasts size-1 dims (and new leading dims) to `shape` with stride 0; -1 keeps a size.
  Tensor expand(const Shape& shape) const;
  Tensor squeeze(int64_t dim) const;
  Tensor squeeze() const;
  Tensor unsqueeze(int64_t dim) const;
  /// A contiguous tensor with the same values (this one if already contiguous). Differentiable.
  Tensor contiguous() const;
  /// A contiguous copy with its own storage. Differentiable.
  Tensor clone() const;
  /// Converts to another dtype (a copy; differentiable between f32 and f64).
  Tensor to(DType dtype) const;

  // ---- autograd ----
  bool requires_grad() const;
  /// Marks a leaf as requiring grad. Throws on a non-leaf (its requirement comes from its inputs).
  Tensor& set_requires_grad(bool on = true);
  bool is_leaf() const { return impl().grad_fn == nullptr; }
  const std::shared_ptr<autograd::Node>& grad_fn() const { return impl().grad_fn; }
  /// The accumulated gradient (undefined before the first backward).
  Tensor grad() const { return impl().grad ? Tensor(impl().grad) : Tensor(); }
  void set_grad(const Tensor& g);
  void zero_grad() { impl().grad.reset(); }
  /// Keep .grad() of this non-leaf after backward (off by default, as in PyTorch).
  void retain_grad();
  /// Back-propagates from this tensor. `grad` may be omitted only for a one-element tensor. The graph's
  /// saved tensors are freed afterwards unless retain_graph; a second backward through a freed graph throws.
  void backward(const Tensor& grad = Tensor(), bool retain_graph = false) const;
  /// The same data, cut off from the graph (no grad_fn, no requires_grad).
  Tensor detach() const;

  TensorImpl& impl() const {
    KG_CHECK(impl_ != nullptr, "operation on an undefined Tensor");
    return *impl_;
  }
  const std::shared_ptr<TensorImpl>& impl_ptr() const { return impl_; }
  bool is_same(const Tensor& o) const { return impl_ == o.impl_; }

 private:
  std::shared_ptr<TensorImpl> impl_;
};

// ---- creation (uninitialised / filled); all contiguous ----
Tensor empty(const Shape& shape, DType dtype = DType::f32);
Tensor zeros(const Shape& shape, DType dtype = DType::f32);
Tensor ones(const Shape& shape, DType dtype = DType::f32);
Tensor full(const Shape& shape, double value, DType dtype = DType::f32);
Tensor empty_like(const Tensor& t);
Tensor zeros_like(const Tensor& t);
Tensor ones_like(const Tensor& t);
/// A 0-d tensor holding v.
Tensor scalar_tensor(double v, DType dtype = DType::f32);
/// 0, 1, ..., n-1.
Tensor arange(int64_t n, DType dtype = DType::i64);
/// Copies `values` (row-major) into a new tensor of `shape`; throws when the counts differ.
template <typename T>
Tensor from_vector(const std::vector<T>& values, const Shape& shape);
Tensor from_vector(std::initializer_list<float> values, const Shape& shape);
/// Wraps caller memory without copying; `deleter` runs when the last user goes away (may be empty).
Tensor from_blob(void* data, const Shape& shape, DType dtype, std::function<void(void*)> deleter = {});

class Generator;
/// Uniform [lo, hi) / normal(mean, std) values drawn from `gen` in row-major order.
Tensor rand(const Shape& shape, Generator& gen, double lo = 0.0, double hi = 1.0, DType dtype = DType::f32);
Tensor randn(const Shape& shape, Generator& gen, double mean = 0.0, double stddev = 1.0,
             DType dtype = DType::f32);
/// A random permutation of 0..n-1 (i64), Fisher-Yates with `gen`.
Tensor randperm(int64_t n, Generator& gen);

/// Copies src into dst elementwise (same shape, any strides, converting dtype). Not differentiable.
void copy_into(const Tensor& dst, const Tensor& src);

}  // namespace kg

// dropout / dropout2d: one mask draw per element (or per (b, c) plane) in row-major order, saved for
// backward.
#include "core/ops/dropout.h"

#include "core/autograd/node.h"
#include "core/ops.h"
#include "core/ops/dispatch.h"
#include "core/random.h"

namespace kg {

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

}  // namespace kg

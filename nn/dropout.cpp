// Dropout layers over the dropout ops.
#include "nn/dropout.h"

#include "core/ops.h"

namespace kg::nn {

Dropout::Dropout(double p, Generator& gen) : p_(p), gen_(gen.next_u64()) {
  KG_CHECK(p >= 0.0 && p <= 1.0, "Dropout: p must be in [0, 1], got ", p);
}
Tensor Dropout::forward(const Tensor& x) const { return dropout(x, p_, is_training(), gen_); }

Dropout2d::Dropout2d(double p, Generator& gen) : p_(p), gen_(gen.next_u64()) {
  KG_CHECK(p >= 0.0 && p <= 1.0, "Dropout2d: p must be in [0, 1], got ", p);
}
Tensor Dropout2d::forward(const Tensor& x) const { return dropout2d(x, p_, is_training(), gen_); }

}  // namespace kg::nn

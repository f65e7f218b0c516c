// Linear layer.
#include "nn/linear.h"

#include "core/ops.h"
#include "nn/init.h"

namespace kg::nn {

Linear::Linear(const Options& o, Generator& gen) : opt_(o) {
  KG_CHECK(o.in >= 1 && o.out >= 1, "Linear: in and out must be >= 1, got ", o.in, ", ", o.out);
  weight = register_parameter("weight", init::torch_default_weight({o.out, o.in}, gen));
  if (o.bias) bias = register_parameter("bias", init::uniform_fan_in({o.out}, o.in, gen));
}

Tensor Linear::forward(const Tensor& x) const {
  KG_CHECK(x.dim() >= 1 && x.size(-1) == opt_.in, "Linear: expected input (..., ", opt_.in, "), got ",
           shape_str(x.shape()));
  return linear(x, weight, bias);
}

}  // namespace kg::nn

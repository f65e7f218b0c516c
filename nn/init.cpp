// Parameter initialisers with torch.nn.init's formulas.
#include "nn/init.h"

#include <cmath>

#include "core/check.h"

namespace kg::nn::init {

Fans fans(const Shape& shape) {
  KG_CHECK(shape.size() >= 2, "init: fan in and fan out need >= 2 dims, got shape ", shape_str(shape));
  int64_t receptive = 1;
  for (size_t i = 2; i < shape.size(); ++i) receptive *= shape[i];
  return {shape[1] * receptive, shape[0] * receptive};
}

double calculate_gain(const std::string& nl, double param) {
  if (nl == "linear" || nl == "sigmoid" || nl.rfind("conv", 0) == 0) return 1.0;
  if (nl == "tanh") return 5.0 / 3.0;
  if (nl == "relu") return std::sqrt(2.0);
  if (nl == "leaky_relu") return std::sqrt(2.0 / (1.0 + param * param));
  if (nl == "selu") return 0.75;
  KG_FAIL("init::calculate_gain: unknown nonlinearity '", nl, "'");
}

Tensor uniform(const Shape& shape, double lo, double hi, Generator& gen, DType dtype) {
  return rand(shape, gen, lo, hi, dtype);
}

Tensor normal(const Shape& shape, double mean, double stddev, Generator& gen, DType dtype) {
  return randn(shape, gen, mean, stddev, dtype);
}

namespace {
double fan_of(const Shape& shape, FanMode mode) {
  const Fans f = fans(shape);
  return static_cast<double>(mode == FanMode::fan_in ? f.in : f.out);
}
}  // namespace

Tensor kaiming_uniform(const Shape& shape, Generator& gen, double a, FanMode mode, const std::string& nl,
                       DType dtype) {
  const double bound = calculate_gain(nl, a) * std::sqrt(3.0 / fan_of(shape, mode));
  return uniform(shape, -bound, bound, gen, dtype);
}

Tensor kaiming_normal(const Shape& shape, Generator& gen, double a, FanMode mode, const std::string& nl,
                      DType dtype) {
  return normal(shape, 0.0, calculate_gain(nl, a) / std::sqrt(fan_of(shape, mode)), gen, dtype);
}

Tensor xavier_uniform(const Shape& shape, Generator& gen, double gain, DType dtype) {
  const Fans f = fans(shape);
  const double bound = gain * std::sqrt(6.0 / static_cast<double>(f.in + f.out));
  return uniform(shape, -bound, bound, gen, dtype);
}

Tensor xavier_normal(const Shape& shape, Generator& gen, double gain, DType dtype) {
  const Fans f = fans(shape);
  return normal(shape, 0.0, gain * std::sqrt(2.0 / static_cast<double>(f.in + f.out)), gen, dtype);
}

Tensor torch_default_weight(const Shape& shape, Generator& gen, DType dtype) {
  return kaiming_uniform(shape, gen, std::sqrt(5.0), FanMode::fan_in, "leaky_relu", dtype);
}

Tensor uniform_fan_in(const Shape& shape, int64_t fan_in, Generator& gen, DType dtype) {
  const double bound = fan_in > 0 ? 1.0 / std::sqrt(static_cast<double>(fan_in)) : 0.0;
  return uniform(shape, -bound, bound, gen, dtype);
}

}  // namespace kg::nn::init

// Parameter initialisers (torch.nn.init semantics), each drawing from an explicit Generator.
// They return new f32 tensors (or `dtype`); modules pass them to register_parameter.
#pragma once

#include <cstdint>
#include <string>

#include "core/random.h"
#include "core/tensor.h"

namespace kg::nn::init {

enum class FanMode { fan_in, fan_out };

struct Fans {
  int64_t in = 1, out = 1;
};
/// torch's _calculate_fan_in_and_fan_out: shape (out, in, k...) -> fan_in = in * prod(k), fan_out = out *
/// prod(k). Throws kg::Error for fewer than 2 dims.
Fans fans(const Shape& shape);

/// torch.nn.init.calculate_gain: "linear"/"conv*"/"sigmoid" 1, "tanh" 5/3, "relu" sqrt(2),
/// "leaky_relu" sqrt(2 / (1 + param^2)), "selu" 3/4. Throws on another name.
double calculate_gain(const std::string& nonlinearity, double param = 0.01);

/// U[lo, hi) and N(mean, std), row-major draws from gen.
Tensor uniform(const Shape& shape, double lo, double hi, Generator& gen, DType dtype = DType::f32);
Tensor normal(const Shape& shape, double mean, double stddev, Generator& gen, DType dtype = DType::f32);

/// kaiming_uniform_: U(-b, b), b = gain * sqrt(3 / fan), gain = calculate_gain(nonlinearity, a).
Tensor kaiming_uniform(const Shape& shape, Generator& gen, double a = 0.0, FanMode mode = FanMode::fan_in,
                       const std::string& nonlinearity = "leaky_relu", DType dtype = DType::f32);
/// kaiming_normal_: N(0, std), std = gain / sqrt(fan).
Tensor kaiming_normal(const Shape& shape, Generator& gen, double a = 0.0, FanMode mode = FanMode::fan_in,
                      const std::string& nonlinearity = "leaky_relu", DType dtype = DType::f32);
/// xavier_uniform_: U(-b, b), b = gain * sqrt(6 / (fan_in + fan_out)); xavier_normal_: std = gain * sqrt(2 /
/// (fan_in + fan_out)).
Tensor xavier_uniform(const Shape& shape, Generator& gen, double gain = 1.0, DType dtype = DType::f32);
Tensor xavier_normal(const Shape& shape, Generator& gen, double gain = 1.0, DType dtype = DType::f32);

/// PyTorch's default Linear/Conv weight: kaiming_uniform(a = sqrt(5)), i.e. U(-1/sqrt(fan_in),
/// 1/sqrt(fan_in)).
Tensor torch_default_weight(const Shape& shape, Generator& gen, DType dtype = DType::f32);
/// PyTorch's default Linear/Conv bias: U(-1/sqrt(fan_in), 1/sqrt(fan_in)) with the weight's fan_in (0 ->
/// bound 0).
Tensor uniform_fan_in(const Shape& shape, int64_t fan_in, Generator& gen, DType dtype = DType::f32);

}  // namespace kg::nn::init

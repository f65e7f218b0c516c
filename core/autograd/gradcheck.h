// gradcheck: compares autograd gradients with central finite differences, in double precision.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "core/tensor.h"

namespace kg::autograd {

struct GradcheckOptions {
  double eps = 1e-6;   // finite-difference step
  double atol = 1e-6;  // |analytic - numeric| <= atol + rtol * |numeric|
  double rtol = 1e-4;
  uint64_t seed = 1;  // for the random output weights
};

struct GradcheckResult {
  bool ok = true;
  double max_abs_err = 0.0;
  std::string report;  // the first mismatches: input, flat index, analytic, numeric
};

/// Checks d(sum(fn(inputs) * w))/d(inputs) for a fixed random w against central differences.
/// `inputs` must be contiguous f64 leaves; the ones with requires_grad are checked (the others are held
/// fixed). To exercise non-contiguous inputs, let fn transpose or slice them before the op under test.
GradcheckResult gradcheck(const std::function<Tensor(const std::vector<Tensor>&)>& fn,
                          const std::vector<Tensor>& inputs, const GradcheckOptions& opt = {});

}  // namespace kg::autograd

// gradcheck: analytic gradient from one backward of sum(out * w); numeric gradient by perturbing each
// input element by +-eps in place (no graph) and differencing the same weighted sum.
#include "core/autograd/gradcheck.h"

#include <cmath>
#include <sstream>

#include "core/ops.h"

namespace kg::autograd {

GradcheckResult gradcheck(const std::function<Tensor(const std::vector<Tensor>&)>& fn,
                          const std::vector<Tensor>& inputs, const GradcheckOptions& opt) {
  for (size_t i = 0; i < inputs.size(); ++i) {
    KG_CHECK(inputs[i].dtype() == DType::f64 && inputs[i].is_contiguous() && inputs[i].is_leaf(),
             "gradcheck: input ", i, " must be a contiguous f64 leaf");
    inputs[i].impl().grad.reset();
  }
  Generator gen(opt.seed);
  Tensor out = fn(inputs);
  KG_CHECK(out.dtype() == DType::f64, "gradcheck: fn must return f64, got ", dtype_name(out.dtype()));
  const Tensor w = randn(out.shape(), gen, 0.0, 1.0, DType::f64);
  sum(mul(out, w)).backward();

  auto weighted = [&]() {
    NoGradGuard ng;
    return sum(mul(fn(inputs), w)).item();
  };

  GradcheckResult res;
  std::ostringstream rep;
  int reported = 0;
  for (size_t i = 0; i < inputs.size(); ++i) {
    const Tensor& x = inputs[i];
    if (!x.requires_grad()) continue;
    Tensor g = x.grad();
    std::vector<double> ga =
        g.defined() ? g.to_vector<double>() : std::vector<double>(static_cast<size_t>(x.numel()), 0.0);
    double* p = x.data<double>();
    for (int64_t j = 0; j < x.numel(); ++j) {
      const double orig = p[j];
      p[j] = orig + opt.eps;
      const double lp = weighted();
      p[j] = orig - opt.eps;
      const double lm = weighted();
      p[j] = orig;
      const double num = (lp - lm) / (2.0 * opt.eps);
      const double err = std::fabs(ga[static_cast<size_t>(j)] - num);
      res.max_abs_err = std::max(res.max_abs_err, err);
      if (!(err <= opt.atol + opt.rtol * std::fabs(num))) {
        res.ok = false;
        if (reported++ < 8)
          rep << "input " << i << " element " << j << ": analytic " << ga[static_cast<size_t>(j)]
              << ", numeric " << num << " (err " << err << ")\n";
      }
    }
  }
  res.report = rep.str();
  return res;
}

}  // namespace kg::autograd

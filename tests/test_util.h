// Shared test helpers: closeness checks that print the first bad indices and the max difference.
#pragma once

#include <gtest/gtest.h>

#include <unistd.h>

#include <atomic>
#include <cmath>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include "core/autograd/gradcheck.h"
#include "core/random.h"
#include "core/tensor.h"

namespace kg::test {

/// A float64 leaf that requires grad, uniform in [lo, hi) from Generator(seed): the input of op tests and
/// gradchecks.
inline Tensor leaf64(const Shape& s, uint64_t seed, double lo = -2.0, double hi = 2.0) {
  Generator g(seed);
  return rand(s, g, lo, hi, DType::f64).set_requires_grad();
}

/// As leaf64, normal with the given mean and unit deviation.
inline Tensor normal_leaf64(const Shape& s, uint64_t seed, double mean = 0.0) {
  Generator g(seed);
  return randn(s, g, mean, 1.0, DType::f64).set_requires_grad();
}

/// A float64 contiguous copy of t, detached, requiring grad when `grad`: a network tensor as a gradcheck
/// input.
inline Tensor as_leaf64(const Tensor& t, bool grad = true) {
  Tensor c = t.detach().to(DType::f64).contiguous().clone();
  if (grad) c.set_requires_grad(true);
  return c;
}

/// An int64 index tensor of shape s, uniform in [0, bound), from Generator(seed).
inline Tensor rand_index(const Shape& s, int64_t bound, uint64_t seed) {
  Generator g(seed);
  std::vector<int64_t> v(static_cast<size_t>(numel_of(s)));
  for (int64_t& e : v) e = static_cast<int64_t>(g.randint(static_cast<uint64_t>(bound)));
  return from_vector(v, s);
}

/// A fresh, empty folder under the system temp dir, removed with everything in it when the object dies.
struct TempDir {
  std::filesystem::path path;
  explicit TempDir(const std::string& tag = "test") {
    static std::atomic<int> counter{0};
    path = std::filesystem::temp_directory_path() /
           ("kg_" + tag + "_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
    std::filesystem::remove_all(path);
    std::filesystem::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
};

/// The message of the kg::Error that f() throws, or "" when it throws none (other exceptions propagate).
template <typename F>
std::string error_message(F&& f) {
  try {
    f();
  } catch (const kg::Error& e) {
    return e.what();
  }
  return "";
}

/// Asserts |a - b| <= atol + rtol * |b| elementwise (same shape); reports the first 5 failures.
inline ::testing::AssertionResult all_close(const Tensor& a, const Tensor& b, double rtol = 1e-5,
                                            double atol = 1e-6) {
  if (a.shape() != b.shape())
    return ::testing::AssertionFailure()
           << "shapes differ: " << shape_str(a.shape()) << " vs " << shape_str(b.shape());
  const std::vector<double> x = a.to_vector<double>(), y = b.to_vector<double>();
  std::ostringstream os;
  int bad = 0;
  double maxd = 0;
  for (size_t i = 0; i < x.size(); ++i) {
    const double d = std::fabs(x[i] - y[i]);
    const bool nan_mismatch = std::isnan(x[i]) != std::isnan(y[i]);
    if (!std::isnan(d)) maxd = std::max(maxd, d);
    if (nan_mismatch || d > atol + rtol * std::fabs(y[i])) {
      if (bad < 5) os << "\n  [" << i << "] " << x[i] << " vs " << y[i];
      ++bad;
    }
  }
  if (bad == 0) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << bad << " of " << x.size() << " elements differ (max |diff| " << maxd
                                       << ", rtol " << rtol << ", atol " << atol << "):" << os.str();
}

inline ::testing::AssertionResult gradcheck_ok(const std::function<Tensor(const std::vector<Tensor>&)>& fn,
                                               const std::vector<Tensor>& inputs,
                                               const autograd::GradcheckOptions& opt = {}) {
  autograd::GradcheckResult r = autograd::gradcheck(fn, inputs, opt);
  if (r.ok) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "gradcheck failed (max err " << r.max_abs_err << "):\n" << r.report;
}

}  // namespace kg::test

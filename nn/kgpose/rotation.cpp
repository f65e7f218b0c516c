// 6D -> R with degenerate-input fallbacks (composed of differentiable ops), and the non-differentiable
// log/exp maps and candidate selection computed in double on the CPU.
#include "nn/kgpose/rotation.h"

#include <cmath>
#include <limits>

#include "core/ops.h"

namespace kg::nn::kgpose {
namespace {

Tensor norm_last(const Tensor& v) { return sqrt(sum(square(v), {-1}, true)); }

Tensor axis_constant(int axis, const Tensor& like) {
  std::vector<double> e(3, 0.0);
  e[static_cast<size_t>(axis)] = 1.0;
  return from_vector(e, {3}).to(like.dtype());
}

}  // namespace

Tensor rotation_from_6d(const Tensor& r6, double eps) {
  KG_CHECK(r6.dim() >= 1 && r6.size(-1) == 6, "rotation_from_6d: expected (..., 6), got ",
           shape_str(r6.shape()));
  const Tensor r1 = r6.slice(-1, 0, 3), r2 = r6.slice(-1, 3, 6);

  Tensor small1;
  {
    NoGradGuard ng;
    small1 = lt(norm_last(r1.detach()), eps);  // (..., 1)
  }
  const Tensor r1s = where(small1, axis_constant(0, r6), r1);
  const Tensor R1 = div(r1s, norm_last(r1s));

  const Tensor c = cross(R1, r2, -1);
  Tensor small2, c_alt;
  {
    NoGradGuard ng;
    small2 = lt(norm_last(c.detach()), eps);
    // The axis least aligned with R1 is never parallel to it: |R1 × e_k| >= sqrt(2/3).
    const Tensor a = abs(R1.detach());
    const Tensor ex = a.slice(-1, 0, 1), ey = a.slice(-1, 1, 2), ez = a.slice(-1, 2, 3);
    const Tensor pick_x = logical_and(le(ex, ey), le(ex, ez));
    const Tensor pick_y = logical_and(logical_not(pick_x), le(ey, ez));
    const Tensor e_alt =
        where(pick_x, axis_constant(0, r6), where(pick_y, axis_constant(1, r6), axis_constant(2, r6)));
    c_alt = cross(R1.detach(), e_alt.expand(R1.shape()).contiguous(), -1);
  }
  const Tensor cs = where(small2, c_alt, c);
  const Tensor R3 = div(cs, norm_last(cs));
  const Tensor R2 = cross(R3, R1, -1);
  return stack({R1, R2, R3}, -1);  // columns
}

Tensor rotation_log(const Tensor& R) {
  KG_CHECK(R.dim() >= 2 && R.size(-1) == 3 && R.size(-2) == 3, "rotation_log: expected (..., 3, 3), got ",
           shape_str(R.shape()));
  NoGradGuard ng;
  const std::vector<double> m = R.to_vector<double>();
  const int64_t n = R.numel() / 9;
  std::vector<double> w(static_cast<size_t>(n * 3));
  for (int64_t i = 0; i < n; ++i) {
    const double* r = m.data() + i * 9;  // row-major r[row*3+col]
    double* o = w.data() + i * 3;
    const double cos_a = std::clamp((r[0] + r[4] + r[8] - 1.0) / 2.0, -1.0, 1.0);
    const double angle = std::acos(cos_a);
    const double vx = r[7] - r[5], vy = r[2] - r[6], vz = r[3] - r[1];  // 2 sin(a) * axis
    if (angle < 1e-6) {
      o[0] = 0.5 * vx, o[1] = 0.5 * vy, o[2] = 0.5 * vz;  // first order: R ≈ I + [w]x
    } else if (M_PI - angle < 1e-3) {
      // Near π, sin(a) -> 0: take the axis from the largest diagonal entry of (R + I) / 2 = a a^T (+ O(π -
      // a)).
      int k = 0;
      if (r[4] > r[0]) k = 1;
      if (r[8] > r[k * 4]) k = 2;
      double axis[3];
      const double d = std::sqrt(std::max(0.0, (r[k * 4] + 1.0) / 2.0));
      for (int j = 0; j < 3; ++j) axis[j] = (j == k) ? d : (r[j * 3 + k] + r[k * 3 + j]) / (4.0 * d);
      // Fix the sign with the antisymmetric part (defined unless the angle is exactly π).
      const double s = axis[0] * vx + axis[1] * vy + axis[2] * vz;
      const double sign = s < 0 ? -1.0 : 1.0;
      const double nrm = std::sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]);
      for (int j = 0; j < 3; ++j) o[j] = sign * angle * axis[j] / nrm;
    } else {
      const double f = angle / (2.0 * std::sin(angle));
      o[0] = f * vx, o[1] = f * vy, o[2] = f * vz;
    }
  }
  Shape s(R.shape().begin(), R.shape().end() - 2);
  s.push_back(3);
  return from_vector(w, s).to(R.dtype());
}

Tensor rotation_exp(const Tensor& wt) {
  KG_CHECK(wt.dim() >= 1 && wt.size(-1) == 3, "rotation_exp: expected (..., 3), got ", shape_str(wt.shape()));
  const std::vector<double> w = wt.to_vector<double>();
  const int64_t n = wt.numel() / 3;
  std::vector<double> m(static_cast<size_t>(n * 9));
  for (int64_t i = 0; i < n; ++i) {
    const double x = w[static_cast<size_t>(i * 3)], y = w[static_cast<size_t>(i * 3 + 1)],
                 z = w[static_cast<size_t>(i * 3 + 2)];
    const double a = std::sqrt(x * x + y * y + z * z);
    // sin(a)/a and (1 - cos a)/a^2 with their series near 0.
    const double s = a < 1e-6 ? 1.0 - a * a / 6.0 : std::sin(a) / a;
    const double c = a < 1e-6 ? 0.5 - a * a / 24.0 : (1.0 - std::cos(a)) / (a * a);
    double* r = m.data() + i * 9;
    r[0] = 1 - c * (y * y + z * z), r[1] = -s * z + c * x * y, r[2] = s * y + c * x * z;
    r[3] = s * z + c * x * y, r[4] = 1 - c * (x * x + z * z), r[5] = -s * x + c * y * z;
    r[6] = -s * y + c * x * z, r[7] = s * x + c * y * z, r[8] = 1 - c * (x * x + y * y);
  }
  Shape s(wt.shape().begin(), wt.shape().end() - 1);
  s.push_back(3);
  s.push_back(3);
  return from_vector(m, s).to(wt.dtype());
}

namespace {
// Index of the row of v (p rows of d values) nearest (Euclidean) to the rows' mean; ties go to the lowest
// index.
int64_t nearest_to_mean(const std::vector<double>& v, int64_t p, int64_t d) {
  std::vector<double> mean(static_cast<size_t>(d), 0.0);
  for (int64_t i = 0; i < p; ++i)
    for (int64_t j = 0; j < d; ++j) mean[static_cast<size_t>(j)] += v[static_cast<size_t>(i * d + j)];
  for (double& x : mean) x /= static_cast<double>(p);
  int64_t best = 0;
  double best_d = std::numeric_limits<double>::infinity();
  for (int64_t i = 0; i < p; ++i) {
    double dist = 0;
    for (int64_t j = 0; j < d; ++j) {
      const double e = v[static_cast<size_t>(i * d + j)] - mean[static_cast<size_t>(j)];
      dist += e * e;
    }
    if (dist < best_d) {
      best_d = dist;
      best = i;
    }
  }
  return best;
}
}  // namespace

CandidateSelection select_candidates(const Tensor& R, const Tensor& t) {
  KG_CHECK(R.dim() == 3 && R.size(1) == 3 && R.size(2) == 3, "select_candidates: R must be (P, 3, 3), got ",
           shape_str(R.shape()));
  KG_CHECK(t.dim() == 2 && t.size(1) == 3 && t.size(0) == R.size(0),
           "select_candidates: t must be (P, 3) with P = ", R.size(0), ", got ", shape_str(t.shape()));
  const int64_t p = R.size(0);
  KG_CHECK(p > 0, "select_candidates: no candidates (empty segment)");
  CandidateSelection s;
  // The chordal mean (the element-wise mean of the matrices) and the candidate nearest to it in Frobenius
  // norm: the paper's argmin ||R_i - R̄||. A mean of rotation vectors would collapse near 180°, where
  // rotation vectors of nearby rotations point in opposite directions.
  s.rotation_index = nearest_to_mean(R.contiguous().to_vector<double>(), p, 9);
  s.translation_index = nearest_to_mean(t.contiguous().to_vector<double>(), p, 3);
  return s;
}

}  // namespace kg::nn::kgpose

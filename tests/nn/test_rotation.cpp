// KGpose rotation geometry: 6D -> R (orthonormal, det +1, degenerate inputs, gradcheck), log/exp maps, and
// candidate selection against a brute-force reference built from quaternions.
#include "nn/kgpose/rotation.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "core/ops.h"
#include "test_util.h"

namespace kg::nn::kgpose {
namespace {

// Checks R^T R = I and det R = +1 for every (3, 3) block; returns the worst deviation.
double orthonormality_error(const Tensor& R) {
  const std::vector<double> m = R.to_vector<double>();
  double worst = 0;
  for (size_t b = 0; b + 9 <= m.size(); b += 9) {
    const double* r = m.data() + b;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        double d = 0;
        for (int k = 0; k < 3; ++k) d += r[k * 3 + i] * r[k * 3 + j];
        worst = std::max(worst, std::fabs(d - (i == j ? 1.0 : 0.0)));
      }
    const double det = r[0] * (r[4] * r[8] - r[5] * r[7]) - r[1] * (r[3] * r[8] - r[5] * r[6]) +
                       r[2] * (r[3] * r[7] - r[4] * r[6]);
    worst = std::max(worst, std::fabs(det - 1.0));
    if (std::isnan(det)) return INFINITY;
  }
  return worst;
}

TEST(Rotation6d, RandomInputsGiveRotations) {
  Generator g(1);
  Tensor r6 = randn({64, 6}, g);
  EXPECT_LT(orthonormality_error(rotation_from_6d(r6)), 1e-5);
  EXPECT_LT(orthonormality_error(rotation_from_6d(r6.to(DType::f64))), 1e-12);
}

TEST(Rotation6d, ColumnConvention) {
  // r1 along x, r2 in the x-y plane: R1 = e_x, R3 = N(e_x × r2) = e_z, R2 = e_z × e_x = e_y -> identity.
  Tensor R = rotation_from_6d(from_vector({2.f, 0.f, 0.f, 0.5f, 3.f, 0.f}, {6}));
  EXPECT_TRUE(test::all_close(R, from_vector({1, 0, 0, 0, 1, 0, 0, 0, 1}, {3, 3}), 0, 1e-7));
  // Columns, not rows: r1 along y gives first column e_y.
  Tensor R2 = rotation_from_6d(from_vector({0.f, 1.f, 0.f, 0.f, 0.f, 1.f}, {6}));
  EXPECT_TRUE(test::all_close(R2.select(1, 0), from_vector({0, 1, 0}, {3}), 0, 1e-7));
}

TEST(Rotation6d, DegenerateInputsAreDefined) {
  Tensor r6 = from_vector({0, 0, 0, 1, 2, 3,   // r1 = 0
                           1, 2, 3, 2, 4, 6,   // r2 parallel to r1
                           1, 0, 0, 0, 0, 0,   // r2 = 0
                           0, 0, 0, 0, 0, 0},  // both zero
                          {4, 6})
                  .set_requires_grad();
  Tensor R = rotation_from_6d(r6);
  EXPECT_LT(orthonormality_error(R), 1e-5);
  sum(R).backward();
  for (double v : r6.grad().to_vector<double>()) EXPECT_TRUE(std::isfinite(v));
}

TEST(Rotation6d, Gradcheck) {
  Generator g(2);
  Tensor r6 = randn({5, 6}, g, 0, 1, DType::f64).set_requires_grad();
  EXPECT_TRUE(test::gradcheck_ok(
      [](const std::vector<Tensor>& v) { return rotation_from_6d(v[0].transpose(0, 1).transpose(0, 1)); },
      {r6}));
  Tensor r6t = randn({6, 5}, g, 0, 1, DType::f64).set_requires_grad();  // non-contiguous input
  EXPECT_TRUE(test::gradcheck_ok(
      [](const std::vector<Tensor>& v) { return rotation_from_6d(v[0].transpose(0, 1)); }, {r6t}));
}

// Rotation matrix of a rotation vector through a unit quaternion (independent of rotation_exp).
std::vector<double> quat_matrix(double x, double y, double z) {
  const double a = std::sqrt(x * x + y * y + z * z);
  const double s = a > 0 ? std::sin(a / 2) / a : 0.5;
  const double qw = std::cos(a / 2), qx = x * s, qy = y * s, qz = z * s;
  return {1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw),     2 * (qx * qz + qy * qw),
          2 * (qx * qy + qz * qw),     1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw),
          2 * (qx * qz - qy * qw),     2 * (qy * qz + qx * qw),     1 - 2 * (qx * qx + qy * qy)};
}

TEST(RotationLog, InvertsQuaternionRotationsIncludingNearZeroAndPi) {
  std::vector<std::array<double, 3>> ws = {{0.3, -0.2, 0.1}, {1e-9, 0, 0},     {0, 0, 0},
                                           {0, 3.1415, 0},   {2.0, 1.0, -1.5}, {-1.7, 2.2, 0.4}};
  std::vector<double> mats;
  for (auto& w : ws) {
    auto m = quat_matrix(w[0], w[1], w[2]);
    mats.insert(mats.end(), m.begin(), m.end());
  }
  Tensor R = from_vector(mats, {static_cast<int64_t>(ws.size()), 3, 3});
  std::vector<double> got = rotation_log(R).to_vector<double>();
  for (size_t i = 0; i < ws.size(); ++i) {
    double nrm = std::sqrt(ws[i][0] * ws[i][0] + ws[i][1] * ws[i][1] + ws[i][2] * ws[i][2]);
    std::array<double, 3> want = ws[i];
    if (nrm > M_PI)
      for (auto& v : want) v *= (nrm - 2 * M_PI) / nrm;  // the principal value
    for (int j = 0; j < 3; ++j)
      EXPECT_NEAR(got[i * 3 + j], want[static_cast<size_t>(j)], 2e-4) << "case " << i;
  }
  EXPECT_TRUE(test::all_close(rotation_exp(rotation_log(R)), R, 0, 1e-9));
}

TEST(SelectCandidates, MatchesBruteForce) {
  Generator g(7);
  const int P = 50;
  std::vector<double> mats, wv, tv;
  for (int i = 0; i < P; ++i) {
    const double x = g.normal(0.5, 0.3), y = g.normal(-0.2, 0.3), z = g.normal(0.1, 0.3);
    wv.insert(wv.end(), {x, y, z});
    auto m = quat_matrix(x, y, z);
    mats.insert(mats.end(), m.begin(), m.end());
    tv.insert(tv.end(), {g.normal(0, 0.05), g.normal(0, 0.05), g.normal(1, 0.05)});
  }
  // Nearest (Euclidean) row of d values to the rows' mean: the chordal mean for d = 9 matrix entries.
  auto brute = [&](const std::vector<double>& v, int d) {
    std::vector<double> mean(static_cast<size_t>(d), 0.0);
    for (int i = 0; i < P; ++i)
      for (int j = 0; j < d; ++j) mean[static_cast<size_t>(j)] += v[static_cast<size_t>(i * d + j)] / P;
    int best = 0;
    double bd = 1e300;
    for (int i = 0; i < P; ++i) {
      double dist = 0;
      for (int j = 0; j < d; ++j)
        dist += std::pow(v[static_cast<size_t>(i * d + j)] - mean[static_cast<size_t>(j)], 2);
      if (dist < bd) bd = dist, best = i;
    }
    return best;
  };
  CandidateSelection s =
      select_candidates(from_vector(mats, {P, 3, 3}).to(DType::f32), from_vector(tv, {P, 3}).to(DType::f32));
  EXPECT_EQ(s.rotation_index, brute(mats, 9));
  EXPECT_EQ(s.translation_index, brute(tv, 3));
  EXPECT_THROW(select_candidates(zeros({0, 3, 3}), zeros({0, 3})), Error);
  EXPECT_THROW(select_candidates(zeros({2, 3, 3}), zeros({3, 3})), Error);
}

// Angle (degrees) between two row-major rotation matrices.
double angle_deg(const double* a, const double* b) {
  double tr = 0;
  for (int i = 0; i < 3; ++i)
    for (int k = 0; k < 3; ++k) tr += a[k * 3 + i] * b[k * 3 + i];
  return std::acos(std::clamp((tr - 1) / 2, -1.0, 1.0)) * 180.0 / M_PI;
}

// Truths near 180° (where rotation vectors flip sign), candidates spread ~15° around each: the candidate
// chosen by the chordal mean stays near the truth, where the one nearest to the mean rotation vector (the old
// rule) is at times an outlier. The test checks both, so that it shows the case it guards against.
TEST(SelectCandidates, ChordalMeanHoldsNear180Degrees) {
  Generator g(11);
  const int P = 40, trials = 60;
  std::vector<double> chordal_err, rotvec_err;
  for (int trial = 0; trial < trials; ++trial) {
    double ax = g.normal(0, 1), ay = g.normal(0, 1), az = g.normal(0, 1);
    const double n = std::sqrt(ax * ax + ay * ay + az * az);
    const double ang = M_PI - std::fabs(g.normal(0, 0.15));  // 180° minus a few degrees
    const std::vector<double> truth = quat_matrix(ax / n * ang, ay / n * ang, az / n * ang);
    std::vector<double> mats;
    for (int i = 0; i < P; ++i) {
      // Perturb the truth by a small random rotation (std 0.15 rad per axis, ~15° in all).
      const std::vector<double> d = quat_matrix(g.normal(0, 0.15), g.normal(0, 0.15), g.normal(0, 0.15));
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
          double v = 0;
          for (int k = 0; k < 3; ++k)
            v += truth[static_cast<size_t>(r * 3 + k)] * d[static_cast<size_t>(k * 3 + c)];
          mats.push_back(v);
        }
    }
    const Tensor R = from_vector(mats, {P, 3, 3});
    const CandidateSelection s = select_candidates(R, zeros({P, 3}, DType::f64));
    chordal_err.push_back(angle_deg(mats.data() + s.rotation_index * 9, truth.data()));
    // The old rule: the candidate nearest to the mean rotation vector.
    const std::vector<double> w = rotation_log(R).to_vector<double>();
    double mean[3] = {0, 0, 0};
    for (int i = 0; i < P; ++i)
      for (int j = 0; j < 3; ++j) mean[j] += w[static_cast<size_t>(i * 3 + j)] / P;
    int best = 0;
    double bd = 1e300;
    for (int i = 0; i < P; ++i) {
      double dist = 0;
      for (int j = 0; j < 3; ++j) dist += std::pow(w[static_cast<size_t>(i * 3 + j)] - mean[j], 2);
      if (dist < bd) bd = dist, best = i;
    }
    rotvec_err.push_back(angle_deg(mats.data() + best * 9, truth.data()));
  }
  std::sort(chordal_err.begin(), chordal_err.end());
  std::sort(rotvec_err.begin(), rotvec_err.end());
  const double chordal_p90 = chordal_err[static_cast<size_t>(trials * 9 / 10)];
  const double rotvec_p90 = rotvec_err[static_cast<size_t>(trials * 9 / 10)];
  EXPECT_LT(chordal_err.back(), 15.0) << "chordal-mean selection picked a candidate far from the truth";
  EXPECT_LT(chordal_p90, 10.0);
  EXPECT_GT(rotvec_p90, 2 * chordal_p90) << "the case no longer separates the two rules";
}

}  // namespace
}  // namespace kg::nn::kgpose

// The keypoint pose solver: the rigid least-squares fit against known poses (exact, noisy, reflection-prone
// configurations, errors), and select_detections with PoseSolver::keypoints on hand-built network outputs.
#include "nn/kgpose/keypoint_fit.h"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <string>
#include <vector>

#include "core/check.h"
#include "core/ops.h"
#include "nn/kgpose/kgpose_net.h"
#include "test_util.h"

namespace kg::nn::kgpose {
namespace {

using Mat3 = std::array<double, 9>;
using Vec3 = std::array<double, 3>;

// Rodrigues: rotation by `angle` about the axis (ax, ay, az), row-major.
Mat3 rotation(double ax, double ay, double az, double angle) {
  const double n = std::sqrt(ax * ax + ay * ay + az * az);
  const double x = ax / n, y = ay / n, z = az / n, c = std::cos(angle), s = std::sin(angle), C = 1 - c;
  return {c + x * x * C,     x * y * C - z * s, x * z * C + y * s,  //
          y * x * C + z * s, c + y * y * C,     y * z * C - x * s,  //
          z * x * C - y * s, z * y * C + x * s, c + z * z * C};
}

Vec3 apply(const Mat3& R, const Vec3& t, const double* m) {
  Vec3 v{};
  for (int i = 0; i < 3; ++i) v[i] = R[i * 3] * m[0] + R[i * 3 + 1] * m[1] + R[i * 3 + 2] * m[2] + t[i];
  return v;
}

// 8 keypoints of an elongated object, metres.
const std::vector<double> kModel = {0.05,  0.01,  0.02,  -0.04, 0.03, 0.01, 0.02,  -0.03,
                                    -0.02, -0.01, -0.02, 0.04,  0.03, 0.02, -0.04, -0.05,
                                    0.0,   -0.01, 0.0,   0.04,  0.03, 0.01, -0.04, 0.0};

std::vector<double> posed(const Mat3& R, const Vec3& t, const std::vector<double>& model) {
  std::vector<double> out;
  for (size_t k = 0; k < model.size() / 3; ++k) {
    const Vec3 v = apply(R, t, &model[k * 3]);
    out.insert(out.end(), v.begin(), v.end());
  }
  return out;
}

TEST(KeypointFit, RecoversAKnownPoseExactly) {
  const Mat3 R = rotation(0.3, -1.0, 0.5, 2.1);
  const Vec3 t = {0.1, -0.05, 0.85};
  const std::vector<double> v = posed(R, t, kModel);
  const RigidFit f = fit_rigid(kModel.data(), v.data(), 8);
  for (int i = 0; i < 9; ++i) EXPECT_NEAR(f.R[i], R[i], 1e-10) << i;
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(f.t[i], t[i], 1e-10) << i;
}

TEST(KeypointFit, NoisyVotesGiveANearbyProperRotation) {
  const Mat3 R = rotation(1, 1, 0, -0.7);
  const Vec3 t = {-0.2, 0.1, 1.0};
  std::vector<double> v = posed(R, t, kModel);
  for (size_t i = 0; i < v.size(); ++i) v[i] += 0.002 * std::sin(3.7 * static_cast<double>(i) + 1.0);  // 2 mm
  const RigidFit f = fit_rigid(kModel.data(), v.data(), 8);
  double tr = 0;  // trace(R̂ᵀR) = 1 + 2 cos(angle)
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) tr += f.R[j * 3 + i] * R[j * 3 + i];
  EXPECT_LT(std::acos(std::min(1.0, (tr - 1) / 2)) * 180 / M_PI, 5.0);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(f.t[i], t[i], 0.005);
}

TEST(KeypointFit, MirroredVotesStillGiveARotation) {
  // Votes that are the model mirrored in x: the best orthogonal map is a reflection; the fit must return the
  // best proper rotation instead (det +1).
  std::vector<double> v = kModel;
  for (size_t k = 0; k < v.size(); k += 3) v[k] = -v[k];
  const RigidFit f = fit_rigid(kModel.data(), v.data(), 8);
  const auto& r = f.R;
  const double det = r[0] * (r[4] * r[8] - r[5] * r[7]) - r[1] * (r[3] * r[8] - r[5] * r[6]) +
                     r[2] * (r[3] * r[7] - r[4] * r[6]);
  EXPECT_NEAR(det, 1.0, 1e-10);
}

TEST(KeypointFit, Errors) {
  EXPECT_NE(test::error_message([] { fit_rigid(kModel.data(), kModel.data(), 2); }).find("at least 3"),
            std::string::npos);
  std::vector<double> bad = kModel;
  bad[4] = std::nan("");
  EXPECT_NE(test::error_message([&] { fit_rigid(kModel.data(), bad.data(), 8); }).find("keypoint 1"),
            std::string::npos);
  EXPECT_EQ(parse_pose_solver("keypoints"), PoseSolver::keypoints);
  EXPECT_EQ(parse_pose_solver("regression"), PoseSolver::regression);
  EXPECT_NE(test::error_message([] { parse_pose_solver("ransac"); }).find("expected regression"),
            std::string::npos);
}

// Hand-built outputs: B = 1, N = 6, C = 3, K = 8. Points 0-2 are class 1, 3-4 class 2, 5 background. Each
// point's votes are its object's posed keypoints plus a per-point error that cancels over the segment, so
// the averaged votes are exact and the fit returns the object's pose; the regression candidates (R = I,
// t = 0) are deliberately different.
TEST(KeypointSolver, SelectDetectionsFitsEachSegmentsAveragedVotes) {
  const int64_t N = 6, C = 3, K = 8;
  const Mat3 R1 = rotation(0, 0, 1, 0.8), R2 = rotation(1, 0.2, 0, -2.0);
  const Vec3 t1 = {0.05, 0.0, 0.8}, t2 = {-0.1, 0.04, 0.9};
  const std::vector<double> v1 = posed(R1, t1, kModel), v2 = posed(R2, t2, kModel);
  const std::vector<int64_t> labels = {1, 1, 1, 2, 2, 0};
  const double e1[] = {0.01, -0.02, 0.01}, e2[] = {0.03, -0.03};
  std::vector<float> votes(static_cast<size_t>(N * K * 3), 0.f);
  for (int64_t n = 0; n < N; ++n)
    for (int64_t i = 0; i < K * 3; ++i) {
      float& dst = votes[static_cast<size_t>(n * K * 3 + i)];
      if (labels[n] == 1) dst = static_cast<float>(v1[i] + e1[n]);
      if (labels[n] == 2) dst = static_cast<float>(v2[i] + e2[n - 3]);
    }
  std::vector<float> mk(static_cast<size_t>(C * K * 3), 0.f);
  for (int64_t c = 1; c < C; ++c)
    for (int64_t i = 0; i < K * 3; ++i)
      mk[static_cast<size_t>(c * K * 3 + i)] = static_cast<float>(kModel[i]);
  KGposeOutputs out;
  out.seg_logits = zeros({1, C, N});
  out.pose_labels = from_vector(labels, {1, N});
  out.kp_votes = from_vector(votes, {1, N, K, 3});
  out.R = from_vector(std::vector<float>{1, 0, 0, 0, 1, 0, 0, 0, 1}, {1, 1, 3, 3})
              .expand({1, N, 3, 3})
              .contiguous();
  out.t = zeros({1, N, 3});
  PredictOptions opt;
  opt.solver = PoseSolver::keypoints;
  opt.model_keypoints = from_vector(mk, {C, K, 3});
  const auto det = select_detections(out, opt);
  ASSERT_EQ(det.size(), 1u);
  ASSERT_EQ(det[0].size(), 2u);
  EXPECT_EQ(det[0][0].cls, 1);
  EXPECT_EQ(det[0][0].num_points, 3);
  EXPECT_EQ(det[0][1].cls, 2);
  for (int i = 0; i < 9; ++i) {
    EXPECT_NEAR(det[0][0].R[i], R1[i], 1e-5) << i;  // f32 votes
    EXPECT_NEAR(det[0][1].R[i], R2[i], 1e-5) << i;
  }
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(det[0][0].t[i], t1[i], 1e-6) << i;
    EXPECT_NEAR(det[0][1].t[i], t2[i], 1e-6) << i;
  }
  // The regression solver on the same outputs returns the candidates instead.
  const auto reg = select_detections(out);
  EXPECT_DOUBLE_EQ(reg[0][0].R[0], 1.0);
  EXPECT_DOUBLE_EQ(reg[0][0].t[2], 0.0);
  // Without model keypoints (or with the wrong K) the keypoint solver says what it needs.
  opt.model_keypoints = Tensor();
  EXPECT_NE(test::error_message([&] { select_detections(out, opt); }).find("needs model keypoints (3, 8, 3)"),
            std::string::npos);
  opt.model_keypoints = zeros({C, 4, 3});
  EXPECT_NE(test::error_message([&] { select_detections(out, opt); }).find("got (3, 4, 3)"),
            std::string::npos);
}

}  // namespace
}  // namespace kg::nn::kgpose

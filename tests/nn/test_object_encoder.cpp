// The object-level pose encoder (nn/kgpose/object_encoder.h): one candidate per segment, its translation as
// the segment's mean point plus the offset, and the in-plane augmentation turned back exactly: with a head
// that always answers "identity, offset d", the output in training is A^T and centre + A^T d, where A must be
// a turn about the camera ray through the segment's mean point.
#include "nn/kgpose/object_encoder.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/autograd/grad_mode.h"
#include "core/ops.h"
#include "test_util.h"

namespace kg::nn::kgpose {
namespace {

constexpr int64_t N = 7;

// Sample 0: points 0-2 class 1 around (0.1, 0, 0.8), points 3-5 class 2 around (-0.2, 0.1, 1.0), point 6
// background. Columns: xyz, rgb, normal.
struct Frame {
  Tensor points, labels;
  std::array<std::array<double, 3>, 3> centre{};  // by class 0..2
  Frame() {
    const double p[N][3] = {{0.12, 0.01, 0.8},   {0.09, -0.02, 0.81}, {0.09, 0.01, 0.79}, {-0.2, 0.12, 1.0},
                            {-0.22, 0.09, 1.02}, {-0.18, 0.09, 0.98}, {0.5, 0.5, 1.5}};
    std::vector<float> v;
    for (int64_t n = 0; n < N; ++n) {
      for (int k = 0; k < 3; ++k) v.push_back(static_cast<float>(p[n][k]));
      for (int k = 0; k < 3; ++k) v.push_back(0.5f);
      for (int k = 0; k < 3; ++k) v.push_back(k == 2 ? -1.f : 0.f);
    }
    points = from_vector<float>(v, {1, N, 9});
    labels = from_vector<int64_t>({1, 1, 1, 2, 2, 2, 0}, {1, N});
    for (int c = 1; c <= 2; ++c)
      for (int k = 0; k < 3; ++k)
        for (int n = (c - 1) * 3; n < c * 3; ++n) centre[c][k] += p[n][k] / 3;
  }
};

// An encoder whose head ignores its input: r6 = identity, offset = d (decimetres).
std::shared_ptr<ObjectPoseEncoder> constant_encoder(bool augment, const std::array<float, 3>& d,
                                                    double outlier_factor = 0) {
  Generator gen(1);
  ObjectPoseEncoder::Options o;
  o.widths = {8};
  o.hidden = {4};
  o.num_classes = 3;
  o.translation = true;
  o.inplane_augment = augment;
  o.outlier_factor = outlier_factor;
  auto enc = std::make_shared<ObjectPoseEncoder>(o, gen);
  NoGradGuard ng;
  for (auto& [name, p] : enc->named_parameters()) zero_(p);
  Tensor bias;
  for (auto& [name, p] : enc->named_parameters())
    if (name.find("bias") != std::string::npos && p.numel() == 9) bias = p;
  EXPECT_TRUE(bias.defined());
  const std::vector<float> b = {1, 0, 0, 0, 1, 0, d[0], d[1], d[2]};
  std::copy(b.begin(), b.end(), bias.data<float>());
  return enc;
}

TEST(ObjectPoseEncoder, OneCandidatePerSegmentAndTheAugmentationTurnsBack) {
  const Frame f;
  const std::array<float, 3> d = {0.3f, -0.2f, 0.5f};
  const auto enc = constant_encoder(true, d);
  for (bool training : {false, true}) {
    if (training)
      enc->train();
    else
      enc->eval();
    ObjectPoseEncoder::Output out;
    {
      NoGradGuard ng;
      out = enc->forward(f.points, f.labels);
    }
    ASSERT_EQ(out.R.shape(), (Shape{1, N, 3, 3}));
    ASSERT_EQ(out.t.shape(), (Shape{1, N, 3}));
    const std::vector<float> R = out.R.contiguous().to_vector<float>(),
                             t = out.t.contiguous().to_vector<float>();
    std::vector<double> angle(3, 0.0);
    for (int64_t n = 0; n < 6; ++n) {
      const int c = n < 3 ? 1 : 2;
      const float* r = R.data() + n * 9;
      const double len = std::sqrt(f.centre[c][0] * f.centre[c][0] + f.centre[c][1] * f.centre[c][1] +
                                   f.centre[c][2] * f.centre[c][2]);
      double Ru[3] = {0, 0, 0}, off[3], off_len = 0, off_u = 0, d_u = 0;
      for (int i = 0; i < 3; ++i) {
        for (int k = 0; k < 3; ++k) Ru[i] += r[i * 3 + k] * f.centre[c][k] / len;
        off[i] = t[n * 3 + i] - f.centre[c][i];
        off_len += off[i] * off[i];
        off_u += off[i] * f.centre[c][i] / len;
        d_u += 0.1 * d[static_cast<size_t>(i)] * f.centre[c][i] / len;
      }
      // R fixes the ray through the segment's centre (a turn about it), and the offset keeps its length and
      // its component along the ray.
      for (int i = 0; i < 3; ++i) EXPECT_NEAR(Ru[i], f.centre[c][i] / len, 1e-5) << n;
      EXPECT_NEAR(std::sqrt(off_len), 0.1 * std::sqrt(0.09 + 0.04 + 0.25), 1e-5) << n;
      EXPECT_NEAR(off_u, d_u, 1e-5) << n;
      const double a = std::acos(std::clamp((r[0] + r[4] + r[8] - 1.0) / 2.0, -1.0, 1.0));
      if (n % 3 == 0) angle[static_cast<size_t>(c)] = a;
      EXPECT_NEAR(a, angle[static_cast<size_t>(c)], 1e-5) << "one candidate per segment, point " << n;
    }
    if (!training) {
      EXPECT_NEAR(angle[1], 0.0, 1e-6);  // no augmentation at inference: the head's identity
      EXPECT_NEAR(angle[2], 0.0, 1e-6);
    } else {
      EXPECT_GT(angle[1], 1e-3);  // turned (the hashed angles are nonzero here)
      EXPECT_GT(angle[2], 1e-3);
      EXPECT_GT(std::fabs(angle[1] - angle[2]), 1e-4);
    }
  }
}

// A point of another object labelled as class 1 (0.4 m away): left out of the segment's mean with an outlier
// factor at inference, and still given the segment's candidate.
TEST(ObjectPoseEncoder, OutliersLeaveTheSegmentMeanAndShareItsCandidate) {
  Frame f;
  std::vector<float> pts = f.points.to_vector<float>();
  std::vector<int64_t> lab = f.labels.to_vector<int64_t>();
  lab[6] = 1;  // the background point (0.5, 0.5, 1.5) joins segment 1
  const Tensor labels = from_vector<int64_t>(lab, {1, N});
  const std::array<float, 3> d = {0.f, 0.f, 0.f};
  for (double factor : {0.0, 3.0}) {
    const auto enc = constant_encoder(false, d, factor);
    enc->eval();
    NoGradGuard ng;
    const std::vector<float> t = enc->forward(f.points, labels).t.contiguous().to_vector<float>();
    for (int k = 0; k < 3; ++k) {
      const double with_outlier = (f.centre[1][k] * 3 + pts[6 * 9 + k]) / 4;
      const double want = factor > 0 ? f.centre[1][k] : with_outlier;
      for (int64_t n : {0, 1, 2, 6})
        EXPECT_NEAR(t[n * 3 + k], want, 1e-5) << "factor " << factor << ", point " << n;
    }
    // In training (the true segments) every point counts.
    enc->train();
    const std::vector<float> tt = enc->forward(f.points, labels).t.contiguous().to_vector<float>();
    for (int k = 0; k < 3; ++k)
      EXPECT_NEAR(tt[k], (f.centre[1][k] * 3 + pts[6 * 9 + k]) / 4, 1e-5) << "factor " << factor;
  }
}

TEST(ObjectPoseEncoder, RejectsBadShapesAndOptions) {
  Generator gen(1);
  ObjectPoseEncoder::Options o;
  o.widths = {};
  EXPECT_THROW(ObjectPoseEncoder(o, gen), Error);
  o.widths = {4};
  ObjectPoseEncoder enc(o, gen);
  EXPECT_THROW(enc.forward(zeros({1, 5, 6}), zeros({1, 5}, DType::i64)), Error);
  EXPECT_THROW(enc.forward(zeros({1, 5, 9}), zeros({1, 4}, DType::i64)), Error);
}

}  // namespace
}  // namespace kg::nn::kgpose

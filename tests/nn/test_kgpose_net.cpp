// KGposeNet assembled: shapes at the presets, gradients end to end, inference entry, input checks.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "core/autograd/grad_mode.h"
#include "core/ops.h"
#include "nn/kgpose/kgpose_net.h"
#include "nn/kgpose_test_inputs.h"
#include "test_util.h"

namespace kg::nn::kgpose {
namespace {

void expect_shape(const Tensor& t, const Shape& s, const char* what) {
  ASSERT_TRUE(t.defined()) << what;
  EXPECT_EQ(t.shape(), s) << what << ": " << shape_str(t.shape());
}

void expect_output_shapes(const KGposeOutputs& out, const KGposeConfig& c, int64_t B) {
  const int64_t N = c.num_points, K = c.num_keypoints;
  expect_shape(out.seg_logits, {B, c.num_classes, N}, "seg_logits");
  expect_shape(out.kp_offsets, {B, K, N, 3}, "kp_offsets");
  expect_shape(out.kp_votes, {B, N, K, 3}, "kp_votes");
  expect_shape(out.kp_center, {B, N, 3}, "kp_center");
  expect_shape(out.R, {B, N, 3, 3}, "R");
  expect_shape(out.t, {B, N, 3}, "t");
  expect_shape(out.pose_labels, {B, N}, "pose_labels");
  expect_shape(out.rgbd, {B, c.final_rgbd_channels, N}, "rgbd");
}

Tensor test_model_keypoints(const KGposeConfig& c, Generator& gen) {
  return randn({c.num_classes, c.num_keypoints, 3}, gen, 0.0, 0.05);
}

/// A network of config `cfg` built from Generator(seed), with random model keypoints from the same stream,
/// in eval mode when `eval`; `gen` continues the stream for the inputs.
struct NetUnderTest {
  KGposeConfig c;
  Generator gen;
  KGposeNet net;
  NetUnderTest(const KGposeConfig& cfg, uint64_t seed, bool eval = false) : c(cfg), gen(seed), net(c, gen) {
    net.set_model_keypoints(test_model_keypoints(c, gen));
    if (eval) net.eval();
  }
  KGposeInputs inputs(int64_t B) { return test::random_kgpose_inputs(c, B, gen); }
  /// Inference forward (no labels, no autograd) of one random frame.
  KGposeOutputs infer_one() {
    KGposeInputs in = inputs(1);
    in.labels = Tensor();
    NoGradGuard ng;
    return net.forward(in);
  }
};

TEST(KGposeNet, ForwardShapesTinyTraining) {
  NetUnderTest t(test::tiny_kgpose_config(), 1);
  const KGposeInputs in = t.inputs(2);
  const KGposeOutputs out = t.net.forward(in);
  expect_output_shapes(out, t.c, 2);
  // Ground-truth labels drive the pose branch in training.
  EXPECT_TRUE(test::all_close(out.pose_labels.to(DType::f64), in.labels.to(DType::f64), 0, 0));
  // kp = p − offset.
  const Tensor xyz = in.points.narrow(2, 0, 3).unsqueeze(2);
  EXPECT_TRUE(test::all_close(add(out.kp_votes, out.kp_offsets.permute({0, 2, 1, 3})),
                              xyz.expand(out.kp_votes.shape()), 1e-5, 1e-6));
}

TEST(KGposeNet, PixelSegmentationHeadLabelsEveryPixelAndLeavesTheRestAlone) {
  KGposeConfig c = test::tiny_kgpose_config();
  NetUnderTest plain(c, 5);
  EXPECT_FALSE(plain.net.forward(plain.inputs(2)).pixel_seg_logits.defined());
  c.pixel_seg_head = true;
  NetUnderTest with(c, 5);
  const KGposeInputs in = with.inputs(2);
  const KGposeOutputs out = with.net.forward(in);
  expect_output_shapes(out, c, 2);
  const int64_t H = in.rgb.size(2), W = in.rgb.size(3);
  expect_shape(out.pixel_seg_logits, {2, c.num_classes, H * W}, "pixel_seg_logits");
  // The head is built last: every other parameter starts as without it; its own are "pixel_seg_head.*".
  const auto a = plain.net.named_parameters(), b = with.net.named_parameters();
  size_t head_params = 0;
  for (const auto& [name, p] : b) {
    if (name.rfind("pixel_seg_head.", 0) == 0) {
      ++head_params;
      continue;
    }
    auto it = std::find_if(a.begin(), a.end(), [&](const auto& q) { return q.first == name; });
    ASSERT_NE(it, a.end()) << name;
    EXPECT_TRUE(test::all_close(p.to(DType::f64), it->second.to(DType::f64), 0, 0)) << name;
  }
  EXPECT_GT(head_params, 0u);
  EXPECT_EQ(b.size(), a.size() + head_params);
  // Its gradient reaches the RGB branch.
  sum(mul(out.pixel_seg_logits, out.pixel_seg_logits)).backward();
  bool rgb_grad = false;
  for (const auto& [name, p] : b)
    if (name.rfind("cnn.", 0) == 0 && p.grad().defined() && max(abs(p.grad())).item() > 0) rgb_grad = true;
  EXPECT_TRUE(rgb_grad);
}

TEST(KGposeNet, ForwardShapesSmallPresetInference) {
  NetUnderTest t(KGposeConfig::small(), 2, true);
  const KGposeOutputs out = t.infer_one();
  expect_output_shapes(out, t.c, 1);
  // Predicted labels = argmax of the segmentation logits.
  EXPECT_TRUE(
      test::all_close(out.pose_labels.to(DType::f64), argmax(out.seg_logits, 1).to(DType::f64), 0, 0));
}

TEST(KGposeNet, ForwardShapesPaperPresetInference) {
  NetUnderTest t(KGposeConfig::paper(), 3, true);
  const KGposeOutputs out = t.infer_one();
  const KGposeConfig& c = t.c;
  expect_output_shapes(out, c, 1);
  EXPECT_EQ(c.num_points, 12800);
  EXPECT_EQ(c.image_height, 480);
  EXPECT_EQ(c.image_width, 640);
}

TEST(KGposeNet, PoseBranchGradientReachesKeypointHead) {
  NetUnderTest t(test::tiny_kgpose_config(), 4);
  KGposeNet& net = t.net;
  Generator& gen = t.gen;
  const KGposeOutputs out = net.forward(t.inputs(2));
  // A loss on the pose candidates only (no keypoint or segmentation term).
  const Tensor wR = randn(out.R.shape(), gen), wt = randn(out.t.shape(), gen);
  const Tensor loss = add(sum(mul(out.R, wR)), sum(mul(out.t, wt)));
  loss.backward();
  int with_grad = 0, total = 0;
  for (const auto& [name, p] : net.kp_head->named_parameters()) {
    ++total;
    ASSERT_TRUE(p.grad().defined()) << "kp_head." << name;
    if (max(abs(p.grad())).item() > 0) ++with_grad;
  }
  EXPECT_GT(total, 0);
  EXPECT_EQ(with_grad, total)
      << "every kp_head parameter is reached through the keypoint graph and the centre";
  // The segmentation head is not on that path (the labels are the ground truth).
  for (const auto& [name, p] : net.seg_head->named_parameters())
    EXPECT_TRUE(!p.grad().defined() || max(abs(p.grad())).item() == 0) << "seg_head." << name;
}

TEST(KGposeNet, PredictReturnsOrthonormalPosesPerPredictedClass) {
  NetUnderTest t(test::tiny_kgpose_config(), 5, true);
  const KGposeConfig& c = t.c;
  KGposeNet& net = t.net;
  const KGposeInputs in = t.inputs(2);
  const auto det = net.predict(in);
  ASSERT_EQ(det.size(), 2u);
  KGposeInputs no_labels = in;
  no_labels.labels = Tensor();
  Tensor labels;
  {
    NoGradGuard ng;
    labels = net.forward(no_labels).pose_labels.contiguous();
  }
  for (int64_t b = 0; b < 2; ++b) {
    std::vector<int64_t> count(static_cast<size_t>(c.num_classes), 0);
    for (int64_t n = 0; n < c.num_points; ++n)
      ++count[static_cast<size_t>(labels.data<int64_t>()[b * c.num_points + n])];
    size_t expected = 0;
    for (int64_t cls = 1; cls < c.num_classes; ++cls) expected += count[static_cast<size_t>(cls)] > 0;
    EXPECT_EQ(det[static_cast<size_t>(b)].size(), expected);
    int64_t prev = 0;
    for (const DetectedPose& d : det[static_cast<size_t>(b)]) {
      EXPECT_GT(d.cls, prev);  // sorted by class, background never reported
      prev = d.cls;
      EXPECT_EQ(d.num_points, count[static_cast<size_t>(d.cls)]);
      EXPECT_GT(d.score, 0.0);
      EXPECT_LE(d.score, 1.0);
      const auto& R = d.R;
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) {
          double dot = 0;
          for (int k = 0; k < 3; ++k)
            dot += R[static_cast<size_t>(k * 3 + i)] * R[static_cast<size_t>(k * 3 + j)];
          EXPECT_NEAR(dot, i == j ? 1.0 : 0.0, 1e-5);
        }
      const double det3 = R[0] * (R[4] * R[8] - R[5] * R[7]) - R[1] * (R[3] * R[8] - R[5] * R[6]) +
                          R[2] * (R[3] * R[7] - R[4] * R[6]);
      EXPECT_NEAR(det3, 1.0, 1e-5);
      for (double v : d.t) EXPECT_TRUE(std::isfinite(v));
    }
  }
  // min_points filters out small segments.
  PredictOptions strict;
  strict.min_points = c.num_points + 1;
  const auto none = net.predict(in, strict);
  for (const auto& v : none) EXPECT_TRUE(v.empty());
  // The keypoint solver takes the network's own model keypoints: the same detections, proper rotations.
  PredictOptions by_kp;
  by_kp.solver = PoseSolver::keypoints;
  const auto kp = net.predict(in, by_kp);
  ASSERT_EQ(kp.size(), det.size());
  for (size_t b = 0; b < kp.size(); ++b) {
    ASSERT_EQ(kp[b].size(), det[b].size());
    for (size_t k = 0; k < kp[b].size(); ++k) {
      EXPECT_EQ(kp[b][k].cls, det[b][k].cls);
      const auto& r = kp[b][k].R;
      EXPECT_NEAR(r[0] * (r[4] * r[8] - r[5] * r[7]) - r[1] * (r[3] * r[8] - r[5] * r[6]) +
                      r[2] * (r[3] * r[7] - r[4] * r[6]),
                  1.0, 1e-9);
    }
  }
}

TEST(KGposeNet, ModelKeypointsAreABufferOfTheStateDict) {
  const KGposeConfig c = test::tiny_kgpose_config();
  Generator gen(6);
  KGposeNet net(c, gen);
  EXPECT_FALSE(net.has_model_keypoints());
  const Tensor kps = test_model_keypoints(c, gen);
  net.set_model_keypoints(kps);
  EXPECT_TRUE(net.has_model_keypoints());
  const TensorMap sd = net.state_dict();
  ASSERT_TRUE(sd.count("model_keypoints"));
  EXPECT_TRUE(test::all_close(sd.at("model_keypoints"), kps, 0, 0));
  Generator gen2(7);
  KGposeNet other(c, gen2);
  other.load_state_dict(sd);
  EXPECT_TRUE(test::all_close(other.model_keypoints(), kps, 0, 0));
  EXPECT_NE(test::error_message([&] {
              net.set_model_keypoints(zeros({3, 8, 3}));
            }).find("(22, 8, 3)"),
            std::string::npos);
}

TEST(KGposeNet, BadInputsNameTheTensor) {
  NetUnderTest t(test::tiny_kgpose_config(), 8);
  const KGposeConfig& c = t.c;
  KGposeNet& net = t.net;
  Generator& gen = t.gen;
  KGposeInputs in = test::random_kgpose_inputs(c, 1, gen);
  KGposeInputs bad = in;
  bad.r2p_up[1] = test::random_index_table(1, 7, 16, 10, gen);
  EXPECT_NE(test::error_message([&] { net.forward(bad); }).find("r2p_up[1]"), std::string::npos);
  bad = in;
  bad.points = zeros({1, 100, 9});
  EXPECT_NE(test::error_message([&] { net.forward(bad); }).find("points"), std::string::npos);
  bad = in;
  bad.labels = zeros({1, c.num_points});
  EXPECT_NE(test::error_message([&] { net.forward(bad); }).find("labels"), std::string::npos);
}

TEST(KGposeConfig, ValidationNamesTheField) {
  KGposeConfig c = KGposeConfig::small();
  c.graph_sparse_ratio = 2;
  EXPECT_NE(test::error_message([&] { c.validate(); }).find("graph_sparse_ratio"), std::string::npos);
  c = KGposeConfig::small();
  c.num_points = 512;  // level 3 would have 8 points < k = 16
  EXPECT_NE(test::error_message([&] { c.validate(); }).find("randla.k_n"), std::string::npos);
  c = KGposeConfig::small();
  c.attention_spatial_kernel = 4;
  EXPECT_NE(test::error_message([&] { c.validate(); }).find("attention_spatial_kernel"), std::string::npos);
  c = KGposeConfig::small();
  c.image_width = 164;
  EXPECT_NE(test::error_message([&] { c.validate(); }).find("multiples of 8"), std::string::npos);
}

}  // namespace
}  // namespace kg::nn::kgpose

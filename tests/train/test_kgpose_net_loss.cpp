// KGposeNet trained end to end by the paper's total loss: every parameter receives a gradient.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "core/ops.h"
#include "nn/kgpose/heads.h"
#include "nn/kgpose/kgpose_net.h"
#include "nn/kgpose/rotation.h"
#include "nn/kgpose_test_inputs.h"
#include "test_util.h"
#include "train/losses.h"

namespace kg::train {
namespace {

using nn::kgpose::KGposeConfig;
using nn::kgpose::KGposeNet;

// Builds the network of c, runs the total loss backward and requires a non-zero gradient in every parameter.
void expect_gradients_everywhere(const KGposeConfig& c, int64_t min_parameters) {
  Generator gen(11);
  KGposeNet net(c, gen);
  net.set_model_keypoints(randn({c.num_classes, c.num_keypoints, 3}, gen, 0.0, 0.05));
  const int64_t B = 2, N = c.num_points, K = c.num_keypoints, P = 16;
  const nn::kgpose::KGposeInputs in = test::random_kgpose_inputs(c, B, gen, /*num_labels=*/3);
  const nn::kgpose::KGposeOutputs out = net.forward(in);

  LossInputs li;
  li.seg_logits = out.seg_logits;
  li.labels = in.labels;
  li.kp_offsets_pred = out.kp_offsets;
  li.kp_offsets_target = randn({B, K, N, 3}, gen, 0.0, 0.05);
  li.t_pred = out.t;
  li.t_target = randn({B, N, 3}, gen, 0.0, 0.1);
  // Objects: classes 1 and 2 of both samples, their selected rotations against random ground truth.
  std::vector<Tensor> Rs;
  std::vector<int64_t> cls;
  for (int64_t b = 0; b < B; ++b)
    for (int64_t k = 1; k <= 2; ++k) {
      Rs.push_back(nn::kgpose::select_object_pose(out.R, out.t, in.labels, b, k).R.unsqueeze(0));
      cls.push_back(k == 1 ? 13 : 2);  // one symmetric (ADD-S), one not (ADD)
    }
  li.R_pred = cat(Rs, 0);
  li.R_gt = nn::kgpose::rotation_from_6d(randn({4, 6}, gen));
  li.model_points = randn({4, P, 3}, gen, 0.0, 0.05);
  li.symmetric = symmetric_flags(from_vector(cls, {4}), {13, 16, 19, 20, 21});
  LossWeights w;
  w.delta = 1.0;
  const LossTerms terms = compute_losses(li, w);
  ASSERT_EQ(terms.first_non_finite(), "");
  terms.total.backward();

  std::vector<std::string> no_grad;
  int64_t count = 0;
  for (const auto& [name, p] : net.named_parameters()) {
    ++count;
    if (!p.grad().defined() || max(abs(p.grad())).item() == 0.0) no_grad.push_back(name);
  }
  EXPECT_GT(count, min_parameters);
  std::string list;
  for (const auto& n : no_grad) list += n + " ";
  EXPECT_TRUE(no_grad.empty()) << no_grad.size() << " of " << count
                               << " parameters without gradient: " << list;
}

TEST(KGposeNetLoss, EveryParameterGetsANonZeroGradientFromTheTotalLoss) {
  expect_gradients_everywhere(test::tiny_kgpose_config(), 100);
}

// The object-level pose encoder (rotation and translation, in-plane augmentation on): its parameters get
// gradients, and the paper's pose branch, which then feeds no output, is not built.
TEST(KGposeNetLoss, ObjectEncoderConfigGetsGradientsEverywhere) {
  KGposeConfig c = test::tiny_kgpose_config();
  c.object_encoder = {16, 32};
  c.object_translation = true;
  c.object_inplane_augment = true;
  expect_gradients_everywhere(c, 90);
  Generator gen(2);
  const KGposeNet net(c, gen);
  EXPECT_FALSE(net.rot_head || net.trans_head || net.kp_graph || net.local_graph);
  ASSERT_TRUE(net.object_encoder);
  KGposeConfig bad = c;
  bad.object_encoder.clear();
  EXPECT_THROW(bad.validate(), Error);  // object_translation without an encoder
}

}  // namespace
}  // namespace kg::train

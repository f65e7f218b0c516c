// Pose heads: PointHead shapes, parameter names, gradients to every parameter, eval-mode independence of
// batch composition; head-output helpers (layout, orthonormal rotations); translation residual values;
// per-object candidate selection (index agreement with select_candidates, gradient routing, empty-segment
// error).
#include "nn/kgpose/heads.h"

#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "core/check.h"
#include "core/ops.h"
#include "core/random.h"
#include "nn/kgpose/rotation.h"
#include "test_util.h"

namespace kg::nn::kgpose {
namespace {

PointHead::Options head_opts(int64_t in, int64_t out) {
  PointHead::Options o;
  o.in = in;
  o.hidden = {32, 16};
  o.out = out;
  return o;
}

Tensor random_labels(int64_t B, int64_t N, int64_t C, Generator& gen) {
  std::vector<int64_t> v(static_cast<size_t>(B * N));
  for (auto& x : v) x = static_cast<int64_t>(gen.randint(static_cast<uint64_t>(C)));
  return from_vector(v, {B, N});
}

TEST(KgHeads, OutputShapes) {
  Generator gen(1);
  const Tensor x = randn({2, 20, 50}, gen);
  PointHead seg(head_opts(20, 22), gen), kp(head_opts(20, 24), gen), rot(head_opts(20, 6), gen),
      tr(head_opts(20, 3), gen);
  EXPECT_EQ(seg(x).shape(), (Shape{2, 22, 50}));
  const Tensor kp_raw = kp(x);
  ASSERT_EQ(kp_raw.shape(), (Shape{2, 24, 50}));
  const Tensor off = keypoint_offsets_from_head(kp_raw);
  ASSERT_EQ(off.shape(), (Shape{2, 50, 8, 3}));
  // Channel k*3 + d of the head is coordinate d of keypoint k.
  const auto raw = kp_raw.contiguous().to_vector<float>(), o = off.contiguous().to_vector<float>();
  for (int64_t b = 0; b < 2; ++b)
    for (int64_t n = 0; n < 50; n += 7)
      for (int64_t k = 0; k < 8; ++k)
        for (int64_t d = 0; d < 3; ++d)
          ASSERT_EQ(o[static_cast<size_t>(((b * 50 + n) * 8 + k) * 3 + d)],
                    raw[static_cast<size_t>((b * 24 + k * 3 + d) * 50 + n)]);
  const Tensor R = rotations_from_head(rot(x));
  ASSERT_EQ(R.shape(), (Shape{2, 50, 3, 3}));
  const Tensor RtR = matmul(R.transpose(2, 3), R);
  EXPECT_TRUE(test::all_close(
      RtR, from_vector({1, 0, 0, 0, 1, 0, 0, 0, 1}, {3, 3}).expand({2, 50, 3, 3}).contiguous(), 1e-4, 1e-4));
  EXPECT_EQ(tr(x).shape(), (Shape{2, 3, 50}));
  EXPECT_NE(test::error_message([&] { seg(randn({2, 19, 50}, gen)); }).find("(B, 20, N)"), std::string::npos);
  EXPECT_NE(test::error_message([&] { keypoint_offsets_from_head(randn({2, 23, 5}, gen)); }), "");
  EXPECT_NE(test::error_message([&] { rotations_from_head(randn({2, 5, 5}, gen)); }), "");
}

TEST(KgHeads, PyTorchParameterNames) {
  Generator gen(2);
  PointHead h(head_opts(8, 6), gen);
  std::vector<std::string> names;
  for (const auto& [k, v] : h.named_parameters()) names.push_back(k);
  const std::vector<std::string> expected = {"layers.0.conv.weight", "layers.0.bn.weight", "layers.0.bn.bias",
                                             "layers.1.conv.weight", "layers.1.bn.weight", "layers.1.bn.bias",
                                             "layers.2.weight",      "layers.2.bias"};
  EXPECT_EQ(names, expected);
  const TensorMap sd = h.state_dict();
  EXPECT_EQ(sd.count("layers.0.bn.running_mean"), 1u);
  EXPECT_EQ(sd.count("layers.1.bn.num_batches_tracked"), 1u);
  EXPECT_EQ(sd.at("layers.0.conv.weight").shape(), (Shape{32, 8, 1}));
  EXPECT_EQ(sd.at("layers.2.weight").shape(), (Shape{6, 16, 1}));
  EXPECT_NE(test::error_message([&] {
              PointHead::Options o = head_opts(8, 6);
              o.hidden = {4, 0};
              PointHead bad(o, gen);
            }),
            "");
}

TEST(KgHeads, GradientsReachEveryParameter) {
  Generator gen(3);
  const Tensor x = randn({2, 12, 40}, gen);
  const Tensor kp_center = randn({2, 40, 3}, gen);
  for (int64_t out : {22, 24, 6, 3}) {
    PointHead h(head_opts(12, out), gen);
    const Tensor raw = h(x);
    Tensor y;
    if (out == 24)
      y = keypoint_offsets_from_head(raw);
    else if (out == 6)
      y = rotations_from_head(raw);
    else if (out == 3)
      y = translation_from_residual(kp_center, raw);
    else
      y = raw;
    sum(mul(y, randn(y.shape(), gen))).backward();
    for (const auto& [name, p] : h.named_parameters()) {
      ASSERT_TRUE(p.grad().defined()) << "out " << out << " " << name;
      double mx = 0;
      for (float g : p.grad().contiguous().to_vector<float>()) mx = std::max(mx, std::fabs(double(g)));
      EXPECT_GT(mx, 0.0) << "out " << out << " " << name;
    }
  }
}

TEST(KgHeads, EvalOutputIndependentOfBatchComposition) {
  Generator gen(4);
  PointHead seg(head_opts(10, 22), gen);
  // A few training steps' forwards so the running statistics are not the identity.
  for (int i = 0; i < 3; ++i) seg(randn({3, 10, 30}, gen, 0.5, 2.0));
  seg.eval();
  const Tensor a = randn({1, 10, 30}, gen), others = randn({2, 10, 30}, gen, 3.0, 5.0);
  const Tensor alone = seg(a);
  const Tensor mixed = seg(cat({others.narrow(0, 0, 1), a, others.narrow(0, 1, 1)}, 0));
  EXPECT_TRUE(test::all_close(mixed.narrow(0, 1, 1), alone, 1e-5, 1e-5));
  // In training mode batch statistics do depend on the batch: the check above is not vacuous.
  seg.train();
  const Tensor t_alone = seg(a), t_mixed = seg(cat({others.narrow(0, 0, 1), a, others.narrow(0, 1, 1)}, 0));
  EXPECT_FALSE(test::all_close(t_mixed.narrow(0, 1, 1), t_alone, 1e-3, 1e-3));
}

TEST(KgHeads, TranslationFromResidualValues) {
  Generator gen(5);
  const Tensor c = randn({2, 7, 3}, gen), d = randn({2, 3, 7}, gen);
  const Tensor t = translation_from_residual(c, d);
  ASSERT_EQ(t.shape(), (Shape{2, 7, 3}));
  const auto cv = c.to_vector<float>(), dv = d.to_vector<float>(), tv = t.contiguous().to_vector<float>();
  for (int64_t b = 0; b < 2; ++b)
    for (int64_t n = 0; n < 7; ++n)
      for (int64_t k = 0; k < 3; ++k)
        EXPECT_FLOAT_EQ(
            tv[static_cast<size_t>((b * 7 + n) * 3 + k)],
            cv[static_cast<size_t>((b * 7 + n) * 3 + k)] + dv[static_cast<size_t>((b * 3 + k) * 7 + n)]);
  EXPECT_NE(test::error_message([&] {
              translation_from_residual(c, randn({2, 3, 6}, gen));
            }).find("delta"),
            std::string::npos);
  EXPECT_NE(test::error_message([&] {
              translation_from_residual(randn({2, 7, 2}, gen), d);
            }).find("kp_center"),
            std::string::npos);
}

TEST(KgHeads, SelectObjectPoseMatchesSelectCandidatesAndRoutesGradient) {
  Generator gen(6);
  const int64_t B = 2, N = 60;
  Tensor R = rotation_exp(mul(randn({B, N, 3}, gen), 0.3)).detach();
  R.set_requires_grad();
  Tensor t = randn({B, N, 3}, gen);
  t.set_requires_grad();
  const Tensor labels = random_labels(B, N, 3, gen);
  const int64_t b = 1, c = 2;
  const auto lab = labels.to_vector<int64_t>();
  std::vector<int64_t> members;
  for (int64_t n = 0; n < N; ++n)
    if (lab[static_cast<size_t>(b * N + n)] == c) members.push_back(n);
  ASSERT_GE(members.size(), 3u);

  const ObjectPose pose = select_object_pose(R, t, labels, b, c);
  const Tensor idx = from_vector(members, {static_cast<int64_t>(members.size())});
  const CandidateSelection ref = select_candidates(index_select(R.detach().select(0, b), 0, idx),
                                                   index_select(t.detach().select(0, b), 0, idx));
  EXPECT_EQ(pose.num_candidates, static_cast<int64_t>(members.size()));
  EXPECT_EQ(pose.rotation_index, members[static_cast<size_t>(ref.rotation_index)]);
  EXPECT_EQ(pose.translation_index, members[static_cast<size_t>(ref.translation_index)]);
  ASSERT_EQ(pose.R.shape(), (Shape{3, 3}));
  ASSERT_EQ(pose.t.shape(), (Shape{3}));
  EXPECT_TRUE(test::all_close(pose.R, R.detach().select(0, b).select(0, pose.rotation_index), 0, 0));
  EXPECT_TRUE(test::all_close(pose.t, t.detach().select(0, b).select(0, pose.translation_index), 0, 0));

  add(sum(pose.R), sum(pose.t)).backward();
  ASSERT_TRUE(R.grad().defined());
  ASSERT_TRUE(t.grad().defined());
  const auto gR = R.grad().contiguous().to_vector<float>(), gt = t.grad().contiguous().to_vector<float>();
  for (int64_t bb = 0; bb < B; ++bb)
    for (int64_t n = 0; n < N; ++n) {
      const bool chosenR = bb == b && n == pose.rotation_index,
                 chosenT = bb == b && n == pose.translation_index;
      for (int64_t k = 0; k < 9; ++k)
        ASSERT_EQ(gR[static_cast<size_t>((bb * N + n) * 9 + k)], chosenR ? 1.0f : 0.0f) << bb << " " << n;
      for (int64_t k = 0; k < 3; ++k)
        ASSERT_EQ(gt[static_cast<size_t>((bb * N + n) * 3 + k)], chosenT ? 1.0f : 0.0f) << bb << " " << n;
    }
}

TEST(KgHeads, SelectObjectPoseErrors) {
  Generator gen(7);
  const Tensor R = rotation_exp(randn({2, 10, 3}, gen)), t = randn({2, 10, 3}, gen);
  const Tensor labels = zeros({2, 10}, DType::i64);
  const std::string msg = test::error_message([&] { select_object_pose(R, t, labels, 1, 5); });
  EXPECT_NE(msg.find("b=1"), std::string::npos) << msg;
  EXPECT_NE(msg.find("c=5"), std::string::npos) << msg;
  EXPECT_NE(test::error_message([&] { select_object_pose(R, t, labels, 2, 0); }), "");
  EXPECT_NE(test::error_message([&] { select_object_pose(R, t, labels.to(DType::f32), 0, 0); }), "");
  EXPECT_NE(test::error_message([&] { select_object_pose(R, randn({2, 9, 3}, gen), labels, 0, 0); }), "");
  // A single-point segment selects that point.
  const Tensor one =
      from_vector(std::vector<int64_t>{0, 0, 0, 4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0}, {2, 10});
  const ObjectPose p = select_object_pose(R, t, one, 0, 4);
  EXPECT_EQ(p.rotation_index, 3);
  EXPECT_EQ(p.translation_index, 3);
}

}  // namespace
}  // namespace kg::nn::kgpose

#include "nn/kgpose/heads.h"

#include <string>
#include <vector>

#include "core/check.h"
#include "core/ops.h"
#include "core/shape.h"
#include "nn/batch_norm.h"
#include "nn/kgpose/rotation.h"

namespace kg::nn::kgpose {
namespace {

/// One hidden block of PointHead: "conv" (1x1, no bias) -> "bn" -> Mish.
class ConvBnMish : public UnaryModule {
 public:
  ConvBnMish(int64_t in, int64_t out, double momentum, Generator& gen) {
    conv = register_module("conv", std::make_shared<Conv1d>(Conv1d::Options{in, out, 1, false}, gen));
    BatchNormBase::Options bo;
    bo.num_features = out;
    bo.momentum = momentum;
    bn = register_module("bn", std::make_shared<BatchNorm1d>(bo));
  }
  Tensor forward(const Tensor& x) const override { return mish(bn->forward(conv->forward(x))); }

  std::shared_ptr<Conv1d> conv;
  std::shared_ptr<BatchNorm1d> bn;
};

}  // namespace

PointHead::PointHead(const Options& opt, Generator& gen) : opt_(opt) {
  KG_CHECK(opt.in >= 1 && opt.out >= 1, "PointHead: in and out must be >= 1, got in=", opt.in,
           " out=", opt.out);
  layers = register_module("layers", std::make_shared<Sequential>());
  int64_t c = opt.in;
  for (size_t i = 0; i < opt.hidden.size(); ++i) {
    KG_CHECK(opt.hidden[i] >= 1, "PointHead: hidden width ", i, " must be >= 1, got ", opt.hidden[i]);
    layers->push_back(std::make_shared<ConvBnMish>(c, opt.hidden[i], opt.bn_momentum, gen));
    c = opt.hidden[i];
  }
  layers->push_back(std::make_shared<Conv1d>(Conv1d::Options{c, opt.out, 1, true}, gen));
}

Tensor PointHead::forward(const Tensor& x) const {
  KG_CHECK(x.defined() && x.dim() == 3 && x.size(1) == opt_.in, "PointHead: expected x of shape (B, ",
           opt_.in, ", N), got ", x.defined() ? shape_str(x.shape()) : std::string("undefined"));
  return layers->forward(x);
}

Tensor keypoint_offsets_from_head(const Tensor& head, int64_t num_keypoints) {
  KG_CHECK(num_keypoints >= 1, "keypoint_offsets_from_head: num_keypoints must be >= 1, got ", num_keypoints);
  KG_CHECK(head.defined() && head.dim() == 3 && head.size(1) == num_keypoints * 3,
           "keypoint_offsets_from_head: expected (B, ", num_keypoints * 3, ", N), got ",
           head.defined() ? shape_str(head.shape()) : std::string("undefined"));
  const int64_t B = head.size(0), N = head.size(2);
  return head.permute({0, 2, 1}).reshape({B, N, num_keypoints, 3});
}

Tensor rotations_from_head(const Tensor& head) {
  KG_CHECK(head.defined() && head.dim() == 3 && head.size(1) == 6,
           "rotations_from_head: expected (B, 6, N), got ",
           head.defined() ? shape_str(head.shape()) : std::string("undefined"));
  return rotation_from_6d(head.permute({0, 2, 1}));
}

Tensor translation_from_residual(const Tensor& kp_center, const Tensor& delta) {
  KG_CHECK(kp_center.defined() && delta.defined(), "translation_from_residual: undefined input");
  KG_CHECK(kp_center.dim() == 3 && kp_center.size(2) == 3,
           "translation_from_residual: kp_center must be (B, N, 3), got ", shape_str(kp_center.shape()));
  KG_CHECK(delta.dim() == 3 && delta.size(1) == 3 && delta.size(0) == kp_center.size(0) &&
               delta.size(2) == kp_center.size(1),
           "translation_from_residual: delta must be (B, 3, N) = (", kp_center.size(0), ", 3, ",
           kp_center.size(1), "), got ", shape_str(delta.shape()));
  return add(kp_center, delta.permute({0, 2, 1}));
}

ObjectPose select_object_pose(const Tensor& R, const Tensor& t, const Tensor& labels, int64_t b, int64_t c) {
  KG_CHECK(R.defined() && t.defined() && labels.defined(), "select_object_pose: undefined input");
  KG_CHECK(R.dim() == 4 && R.size(2) == 3 && R.size(3) == 3,
           "select_object_pose: R must be (B, N, 3, 3), got ", shape_str(R.shape()));
  const int64_t B = R.size(0), N = R.size(1);
  KG_CHECK(t.shape() == (Shape{B, N, 3}), "select_object_pose: t must be (", B, ", ", N, ", 3), got ",
           shape_str(t.shape()));
  KG_CHECK(labels.dtype() == DType::i64 && labels.shape() == (Shape{B, N}),
           "select_object_pose: labels must be i64 (", B, ", ", N, "), got ", dtype_name(labels.dtype()), " ",
           shape_str(labels.shape()));
  KG_CHECK(is_floating(R.dtype()) && is_floating(t.dtype()), "select_object_pose: R and t must be f32/f64");
  KG_CHECK(b >= 0 && b < B, "select_object_pose: batch index ", b, " outside [0, ", B, ")");

  const std::vector<int64_t> lab = labels.select(0, b).contiguous().to_vector<int64_t>();
  std::vector<int64_t> members;
  for (int64_t n = 0; n < N; ++n)
    if (lab[static_cast<size_t>(n)] == c) members.push_back(n);
  KG_CHECK(!members.empty(), "select_object_pose: sample b=", b, " has no point with label c=", c,
           " (empty segment, no pose candidates)");

  const Tensor Rb = R.select(0, b), tb = t.select(0, b);  // (N, 3, 3), (N, 3)
  CandidateSelection sel;
  {
    // Selection is not differentiable: run it on detached copies of the segment's candidates.
    NoGradGuard no_grad;
    const Tensor idx = from_vector(members, {static_cast<int64_t>(members.size())});
    sel = select_candidates(index_select(Rb.detach(), 0, idx), index_select(tb.detach(), 0, idx));
  }
  ObjectPose out;
  out.num_candidates = static_cast<int64_t>(members.size());
  out.rotation_index = members[static_cast<size_t>(sel.rotation_index)];
  out.translation_index = members[static_cast<size_t>(sel.translation_index)];
  out.R = Rb.select(0, out.rotation_index);
  out.t = tb.select(0, out.translation_index);
  return out;
}

}  // namespace kg::nn::kgpose

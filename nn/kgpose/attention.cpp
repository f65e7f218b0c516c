// Attention block of paper eq. (1): functional core (used by the module and by the f64 gradchecks) + module.
#include "nn/kgpose/attention.h"

#include <algorithm>

#include "core/check.h"
#include "core/ops.h"
#include "nn/activation.h"
#include "nn/batch_norm.h"
#include "nn/conv.h"
#include "nn/linear.h"
#include "nn/sequential.h"

namespace kg::nn::kgpose {
namespace {

int64_t expected_rank(FeatureKind kind) { return kind == FeatureKind::image ? 4 : 3; }
const char* kind_name(FeatureKind kind) {
  return kind == FeatureKind::image ? "image (B, C, H, W)" : "point (B, C, N)";
}

void check_rank(const Tensor& t, FeatureKind kind, const char* what) {
  KG_CHECK(t.defined() && t.dim() == expected_rank(kind), "attention: expected ", what, " to be ",
           kind_name(kind), ", got ", t.defined() ? shape_str(t.shape()) : std::string("undefined"));
}

}  // namespace

Tensor channel_gate(const Tensor& z, const Tensor& mlp0_w, const Tensor& mlp0_b, const Tensor& mlp2_w,
                    const Tensor& mlp2_b) {
  KG_CHECK(z.dim() >= 3, "channel_gate: expected z (B, C, ...), got ", shape_str(z.shape()));
  const int64_t B = z.size(0), C = z.size(1);
  const Tensor flat = z.reshape({B, C, -1});
  const Tensor avg = mean(flat, {2});     // (B, C)
  const Tensor mx = max(flat, 2).values;  // (B, C)
  auto mlp = [&](const Tensor& d) { return linear(relu(linear(d, mlp0_w, mlp0_b)), mlp2_w, mlp2_b); };
  Shape gshape(static_cast<size_t>(z.dim()), 1);
  gshape[0] = B;
  gshape[1] = C;
  return sigmoid(add(mlp(avg), mlp(mx))).reshape(gshape);
}

Tensor spatial_gate(const Tensor& z, FeatureKind kind, const AttentionTensors& t, bool training,
                    double momentum, const BatchNormHooks& hooks) {
  check_rank(z, kind, "z");
  // [mean, max] over channels: (B, 2, spatial...).
  const Tensor maps = cat({mean(z, {1}, true), max(z, 1, true).values}, 1);
  Tensor s;
  if (kind == FeatureKind::image) {
    KG_CHECK(t.sa_w.dim() == 4 && t.sa_w.size(2) % 2 == 1,
             "spatial_gate: expected sa_w (1, 2, k, k) with odd k, got ", shape_str(t.sa_w.shape()));
    s = conv2d(maps, t.sa_w, Tensor(), 1, t.sa_w.size(2) / 2);
  } else {
    s = pointwise_conv(maps, t.sa_w, Tensor());
  }
  s = hooks.batch_norm(s, t.sa_bn_w, t.sa_bn_b, t.sa_bn_running_mean, t.sa_bn_running_var, training,
                       momentum);
  return sigmoid(s);
}

Tensor attention_forward(const Tensor& x, const Tensor& y, FeatureKind kind, const AttentionTensors& t,
                         bool training, double momentum, const BatchNormHooks& hooks) {
  check_rank(x, kind, "x");
  check_rank(y, kind, "y");
  bool same = x.size(0) == y.size(0);
  for (int64_t d = 2; d < x.dim(); ++d) same = same && x.size(d) == y.size(d);
  KG_CHECK(same, "attention: x ", shape_str(x.shape()), " and y ", shape_str(y.shape()),
           " must agree in batch and spatial sizes");
  Tensor z = pointwise_conv(cat({x, y}, 1), t.conv_w, Tensor());
  z = hooks.batch_norm(z, t.bn_w, t.bn_b, t.bn_running_mean, t.bn_running_var, training, momentum);
  z = mul(z, channel_gate(z, t.mlp0_w, t.mlp0_b, t.mlp2_w, t.mlp2_b));
  z = mul(z, spatial_gate(z, kind, t, training, momentum, hooks));
  return mish(add(x, z));
}

Attention::Attention(FeatureKind kind, const AttentionOptions& opt, Generator& gen) : kind_(kind), opt_(opt) {
  KG_CHECK(opt.x_channels > 0 && opt.y_channels > 0, "Attention: channel counts must be positive, got x ",
           opt.x_channels, ", y ", opt.y_channels);
  KG_CHECK(opt.reduction > 0, "Attention: reduction must be positive, got ", opt.reduction);
  KG_CHECK(opt.spatial_kernel > 0 && opt.spatial_kernel % 2 == 1,
           "Attention: spatial_kernel must be odd, got ", opt.spatial_kernel);
  const int64_t C = opt.x_channels, Cin = opt.x_channels + opt.y_channels;
  const int64_t hidden = std::max<int64_t>(C / opt.reduction, 1);
  BatchNormBase::Options bn_opt;
  bn_opt.num_features = C;
  bn_opt.momentum = opt.bn_momentum;
  BatchNormBase::Options sbn_opt = bn_opt;
  sbn_opt.num_features = 1;

  std::shared_ptr<BatchNormBase> bn, sbn;
  if (kind == FeatureKind::image) {
    auto conv =
        register_module("conv", std::make_shared<Conv2d>(Conv2d::Options{Cin, C, 1, 1, 0, 1, false}, gen));
    t_.conv_w = conv->weight;
    bn = register_module("bn", std::make_shared<BatchNorm2d>(bn_opt));
  } else {
    auto conv = register_module("conv", std::make_shared<Conv1d>(Conv1d::Options{Cin, C, 1, false}, gen));
    t_.conv_w = conv->weight;
    bn = register_module("bn", std::make_shared<BatchNorm1d>(bn_opt));
  }
  t_.bn_w = bn->weight;
  t_.bn_b = bn->bias;
  t_.bn_running_mean = bn->running_mean;
  t_.bn_running_var = bn->running_var;
  t_.bn_num_batches_tracked = bn->num_batches_tracked;
  bn_ = bn;

  auto cg = register_module("channel_gate", std::make_shared<Module>());
  auto mlp = cg->register_module("mlp", std::make_shared<Sequential>());
  auto l0 = mlp->push_back(std::make_shared<Linear>(Linear::Options{C, hidden, true}, gen));
  mlp->push_back(std::make_shared<ReLU>());
  auto l2 = mlp->push_back(std::make_shared<Linear>(Linear::Options{hidden, C, true}, gen));
  t_.mlp0_w = l0->weight;
  t_.mlp0_b = l0->bias;
  t_.mlp2_w = l2->weight;
  t_.mlp2_b = l2->bias;

  auto sg = register_module("spatial_gate", std::make_shared<Module>());
  if (kind == FeatureKind::image) {
    const int64_t k = opt.spatial_kernel;
    auto conv = sg->register_module(
        "conv", std::make_shared<Conv2d>(Conv2d::Options{2, 1, k, 1, k / 2, 1, false}, gen));
    t_.sa_w = conv->weight;
    sbn = sg->register_module("bn", std::make_shared<BatchNorm2d>(sbn_opt));
  } else {
    auto conv = sg->register_module("conv", std::make_shared<Conv1d>(Conv1d::Options{2, 1, 1, false}, gen));
    t_.sa_w = conv->weight;
    sbn = sg->register_module("bn", std::make_shared<BatchNorm1d>(sbn_opt));
  }
  t_.sa_bn_w = sbn->weight;
  t_.sa_bn_b = sbn->bias;
  t_.sa_bn_running_mean = sbn->running_mean;
  t_.sa_bn_running_var = sbn->running_var;
  t_.sa_bn_num_batches_tracked = sbn->num_batches_tracked;
}

Tensor Attention::forward(const Tensor& x, const Tensor& y) const {
  KG_CHECK(x.defined() && x.dim() >= 2 && x.size(1) == opt_.x_channels, "Attention: expected x with ",
           opt_.x_channels, " channels, got ", x.defined() ? shape_str(x.shape()) : std::string("undefined"));
  KG_CHECK(y.defined() && y.dim() >= 2 && y.size(1) == opt_.y_channels, "Attention: expected y with ",
           opt_.y_channels, " channels, got ", y.defined() ? shape_str(y.shape()) : std::string("undefined"));
  if (is_training()) {  // as nn::BatchNorm*'s forward does for the layers it runs itself
    for (const Tensor* n : {&t_.bn_num_batches_tracked, &t_.sa_bn_num_batches_tracked})
      if (n->defined()) n->data<int64_t>()[0] += 1;
  }
  return attention_forward(x, y, kind_, t_, is_training(), opt_.bn_momentum, bn_->hooks());
}

}  // namespace kg::nn::kgpose

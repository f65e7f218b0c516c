// Graph embeddings of KGpose: EdgeConv, keypoint-graph embedding, local graph embedding (the feature-space
// k-NN is in knn_graph.cpp).
#include "nn/kgpose/graph_embedding.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>

#include "core/check.h"
#include "core/ops.h"
#include "core/parallel.h"
#include "nn/batch_norm.h"
#include "nn/linear.h"

namespace kg::nn::kgpose {
namespace {

void check_bn_tensors(const Tensor& w, int64_t O, const char* who) {
  KG_CHECK(!w.defined() || (w.dim() == 1 && w.size(0) == O), who, ": expected BatchNorm tensors of shape (",
           O, "), got ", shape_str(w.shape()));
}

}  // namespace

Tensor edge_conv_forward(const Tensor& x, const Tensor& idx, const EdgeConvTensors& t, bool training,
                         double momentum, const BatchNormHooks& hooks) {
  KG_CHECK(x.defined() && x.dim() == 3, "EdgeConv: expected x (B, C, N), got ",
           x.defined() ? shape_str(x.shape()) : std::string("undefined"));
  KG_CHECK(idx.defined() && idx.dim() == 3 && idx.dtype() == DType::i64 && idx.size(0) == x.size(0) &&
               idx.size(1) <= x.size(2),
           "EdgeConv: expected idx (B = ", x.size(0), ", M <= ", x.size(2), ", K) i64, got ",
           idx.defined() ? shape_str(idx.shape()) + " " + dtype_name(idx.dtype()) : std::string("undefined"));
  KG_CHECK(t.theta_w.defined() && t.phi_w.defined() && t.theta_w.shape() == t.phi_w.shape(),
           "EdgeConv: theta and phi weights must have one shape, got ", shape_str(t.theta_w.shape()), " and ",
           shape_str(t.phi_w.shape()));
  const int64_t O = t.theta_w.size(0), M = idx.size(1);
  check_bn_tensors(t.bn_w, O, "EdgeConv");
  const Tensor tx = pointwise_conv(x, t.theta_w, Tensor());  // (B, O, N)
  const Tensor px = pointwise_conv(x.slice(2, 0, M), t.phi_w, Tensor());
  // θ·x_i + φ·x_i at the centres, minus θ·x_j at the neighbours, BN, Mish and the max over j in one op that
  // never materialises the (B, O, M, K) edges (the composite's several 50 MB tensors at the paper's size).
  const Tensor centre = add(tx.slice(2, 0, M), px);  // (B, O, M)
  // Synchronised BatchNorm (a stat reducer set by data-parallel training): the fused op takes its batch
  // statistics from this process alone, so take the composite path, whose BatchNorm is reduced.
  if (hooks.synchronises(training)) {
    const Tensor e = sub(centre.unsqueeze(3), gather_neighbors(tx, idx));  // (B, O, M, K)
    return max(mish(hooks.batch_norm(e, t.bn_w, t.bn_b, t.bn_running_mean, t.bn_running_var, true, momentum)),
               3)
        .values;
  }
  return edge_bn_mish_max(centre, tx, idx, t.bn_w, t.bn_b, t.bn_running_mean, t.bn_running_var, training,
                          hooks.momentum(momentum));
}

EdgeConv::EdgeConv(const Options& opt, Generator& gen) : opt_(opt) {
  KG_CHECK(opt.in > 0 && opt.out > 0, "EdgeConv: channel counts must be positive, got in ", opt.in, ", out ",
           opt.out);
  auto theta = register_module(
      "theta", std::make_shared<Conv2d>(Conv2d::Options{opt.in, opt.out, 1, 1, 0, 1, false}, gen));
  auto phi = register_module(
      "phi", std::make_shared<Conv2d>(Conv2d::Options{opt.in, opt.out, 1, 1, 0, 1, false}, gen));
  BatchNormBase::Options bo;
  bo.num_features = opt.out;
  bo.momentum = opt.bn_momentum;
  auto bn = register_module("bn", std::make_shared<BatchNorm2d>(bo));
  bn_ = bn;
  t_ = EdgeConvTensors{theta->weight, phi->weight, bn->weight, bn->bias, bn->running_mean, bn->running_var};
}

Tensor EdgeConv::forward(const Tensor& x, const Tensor& idx) const {
  KG_CHECK(x.defined() && x.dim() == 3 && x.size(1) == opt_.in, "EdgeConv: expected x (B, ", opt_.in,
           ", N), got ", x.defined() ? shape_str(x.shape()) : std::string("undefined"));
  return edge_conv_forward(x, idx, t_, is_training(), opt_.bn_momentum, bn_->hooks());
}

Tensor model_keypoints_per_point(const Tensor& model_kps, const Tensor& labels) {
  KG_CHECK(model_kps.defined() && model_kps.dim() == 3 && model_kps.size(2) == 3,
           "model_keypoints_per_point: expected model_kps (num_classes, K, 3), got ",
           model_kps.defined() ? shape_str(model_kps.shape()) : std::string("undefined"));
  KG_CHECK(labels.defined() && labels.dim() == 2 && labels.dtype() == DType::i64,
           "model_keypoints_per_point: expected labels (B, N) i64, got ",
           labels.defined() ? shape_str(labels.shape()) + " " + dtype_name(labels.dtype())
                            : std::string("undefined"));
  const Tensor rows = index_select(model_kps, 0, labels.reshape({-1}));  // (B*N, K, 3), label range checked
  return rows.reshape({labels.size(0), labels.size(1), model_kps.size(1), 3});
}

KeypointGraphEmbedding::KeypointGraphEmbedding(const Options& opt, Generator& gen) : opt_(opt) {
  KG_CHECK(opt.out > 0, "KeypointGraphEmbedding: out must be positive, got ", opt.out);
  auto lin = register_module("linear", std::make_shared<Linear>(Linear::Options{12, opt.out, true}, gen));
  weight_ = lin->weight;
  bias_ = lin->bias;
}

Tensor KeypointGraphEmbedding::forward(const Tensor& kp, const Tensor& model) const {
  KG_CHECK(kp.defined() && model.defined() && kp.dim() == 4 && kp.size(3) == 3 && kp.shape() == model.shape(),
           "KeypointGraphEmbedding: expected kp and model of one shape (B, N, K, 3), got ",
           kp.defined() ? shape_str(kp.shape()) : std::string("undefined"), " and ",
           model.defined() ? shape_str(model.shape()) : std::string("undefined"));
  const Tensor v = cat({kp, model}, 3);                     // p̄_i: (B, N, K, 6)
  const Tensor c = mean(v, {2}, true);                      // p̄_c: (B, N, 1, 6)
  const Tensor e = cat({sub(v, c), v}, 3);                  // (B, N, K, 12)
  const Tensor h = mish(linear(e, weight_, bias_));         // (B, N, K, out)
  return max(h, 2).values.permute({0, 2, 1}).contiguous();  // (B, out, N)
}

LocalGraphEmbedding::LocalGraphEmbedding(const Options& opt, Generator& gen) : opt_(opt) {
  KG_CHECK(opt.in > 0 && opt.width > 0 && opt.out > 0 && opt.layers > 0 && opt.k > 0 && opt.sparse_ratio > 0,
           "LocalGraphEmbedding: in, width, out, layers, k and sparse_ratio must be positive");
  BatchNormBase::Options bo;
  bo.num_features = opt.width;
  bo.momentum = opt.bn_momentum;
  auto list = register_module("layers", std::make_shared<ModuleList>());
  for (int64_t l = 0; l < opt.layers; ++l) {
    auto m = list->push_back(std::make_shared<Module>());
    const int64_t in = l == 0 ? opt.in : opt.width;
    Layer L;
    L.dense = m->register_module(
        "dense", std::make_shared<EdgeConv>(EdgeConv::Options{in, opt.width, opt.bn_momentum}, gen));
    L.sparse = m->register_module(
        "sparse", std::make_shared<EdgeConv>(EdgeConv::Options{in, opt.width, opt.bn_momentum}, gen));
    L.fuse = m->register_module(
        "fuse", std::make_shared<Conv1d>(Conv1d::Options{2 * opt.width, opt.width, 1, false}, gen));
    L.fuse_bn = m->register_module("fuse_bn", std::make_shared<BatchNorm1d>(bo));
    layers_.push_back(L);
  }
  mlp_ = register_module(
      "mlp", std::make_shared<Conv1d>(Conv1d::Options{opt.layers * opt.width, opt.out, 1, false}, gen));
  BatchNormBase::Options mo = bo;
  mo.num_features = opt.out;
  mlp_bn_ = register_module("mlp_bn", std::make_shared<BatchNorm1d>(mo));
}

Tensor LocalGraphEmbedding::forward(const Tensor& x, const Tensor& up_idx) const {
  KG_CHECK(x.defined() && x.dim() == 3 && x.size(1) == opt_.in, "LocalGraphEmbedding: expected x (B, ",
           opt_.in, ", N), got ", x.defined() ? shape_str(x.shape()) : std::string("undefined"));
  const int64_t B = x.size(0), N = x.size(2), M = N / opt_.sparse_ratio;
  KG_CHECK(M >= opt_.k, "LocalGraphEmbedding: the sparse graph needs N / sparse_ratio = ", M,
           " >= k = ", opt_.k, " points (N = ", N, ")");
  KG_CHECK(up_idx.defined() && up_idx.dim() == 3 && up_idx.dtype() == DType::i64 && up_idx.size(0) == B &&
               up_idx.size(1) == N && up_idx.size(2) == 1,
           "LocalGraphEmbedding: expected up_idx (", B, ", ", N, ", 1) i64, got ",
           up_idx.defined() ? shape_str(up_idx.shape()) + " " + dtype_name(up_idx.dtype())
                            : std::string("undefined"));
  std::vector<Tensor> outs;
  Tensor h = x;
  for (const Layer& L : layers_) {
    const Tensor dense = L.dense->forward(h, knn_feature_graph(h, opt_.k));  // (B, W, N)
    const Tensor hs = h.slice(2, 0, M);
    const Tensor sparse = L.sparse->forward(hs, knn_feature_graph(hs, opt_.k));  // (B, W, M)
    const Tensor up = gather_neighbors(sparse, up_idx).squeeze(3);               // (B, W, N); checks [0, M)
    h = mish(L.fuse_bn->forward(L.fuse->forward(cat({dense, up}, 1))));
    outs.push_back(h);
  }
  return mish(mlp_bn_->forward(mlp_->forward(cat(outs, 1))));
}

}  // namespace kg::nn::kgpose

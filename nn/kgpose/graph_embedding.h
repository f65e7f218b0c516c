// KGpose's graph embeddings (paper eq. 4 and the local graph embedding), per design.md:
// - knn_feature_graph: k nearest neighbours in feature space (DGCNN's dynamic graph), memory O(N * chunk);
// - EdgeConv: θ·(x_i − x_j) + φ·x_i -> BatchNorm -> Mish -> max over the k neighbours j;
// - KeypointGraphEmbedding: per point, the graph of its 8 voted keypoints joined with its class's model
//   keypoints, embedded by a shared linear layer, Mish and a max over the 8 edges;
// - LocalGraphEmbedding: L EdgeConv layers over dense and sparse k-NN graphs, fused, concatenated -> MLP.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "core/random.h"
#include "nn/batch_norm.h"
#include "nn/conv.h"
#include "nn/module.h"

namespace kg::nn::kgpose {

/// Indices of the k nearest neighbours of every point in feature space (squared Euclidean distance).
/// feats: (B, C, N) f32/f64, any strides, never differentiated -> idx (B, N, k) i64, nearest first. The point
/// itself is always its own first neighbour (DGCNN includes it at distance 0; forcing it keeps that true
/// under rounding and duplicates); the rest are sorted by distance, ties broken by the lower index.
/// Distances |x_i|² − 2 x_iᵀx_j + |x_j|² come from GEMM tiles of min(chunk, 224) rows × 512 columns, each
/// scanned for the k best while it is in cache (nn/kgpose/knn_graph.cpp), so memory is O(threads · tile) plus
/// a (C + 2) × N copy per sample; the result does not depend on chunk. Points with NaN/inf features fall back
/// to an exact per-row sort (NaN last). Throws kg::Error unless 1 <= k <= N, feats is 3-D floating, chunk
/// >= 1.
Tensor knn_feature_graph(const Tensor& feats, int64_t k, int64_t chunk = 512);

/// Tensors of one EdgeConv layer (module handles or test copies): theta_w, phi_w (O, C, 1, 1) (1x1 Conv2d
/// weights, no bias since BatchNorm follows), bn_*: (O).
struct EdgeConvTensors {
  Tensor theta_w, phi_w, bn_w, bn_b, bn_running_mean, bn_running_var;
};

/// EdgeConv: out[b, o, i] = max_j Mish(BN(θ·(x_i − x_j) + φ·x_i))[b, o, i, j] over j in idx[b, i, :].
/// x: (B, C, N), idx: (B, M, K) i64 into [0, N) with M <= N (rows i = 0..M-1 of x are the centres)
/// -> (B, O, M). θ is applied before the gather (θ·x_i − θ·x_j, the same by linearity, K times cheaper);
/// BatchNorm2d runs over the (B, O, M, K) edge features as in DGCNN. Differentiable in x and the tensors;
/// idx is a constant. `hooks`: the BatchNorm's reducer and momentum override (EdgeConv passes its bn's).
/// Throws kg::Error on bad shapes.
Tensor edge_conv_forward(const Tensor& x, const Tensor& idx, const EdgeConvTensors& t, bool training,
                         double momentum, const BatchNormHooks& hooks = {});

/// EdgeConv as a module: "theta.weight", "phi.weight" (Conv2d 1x1, no bias), "bn.*" (BatchNorm2d).
class EdgeConv : public Module {
 public:
  struct Options {
    int64_t in = 1, out = 1;
    double bn_momentum = 0.1;
  };
  EdgeConv(const Options& opt, Generator& gen);
  /// x: (B, in, N), idx: (B, M, K) -> (B, out, M).
  Tensor forward(const Tensor& x, const Tensor& idx) const;
  EdgeConvTensors tensors() const { return t_; }
  const Options& options() const { return opt_; }

 private:
  Options opt_;
  EdgeConvTensors t_;
  std::shared_ptr<BatchNormBase> bn_;  // its tensors are in t_; its hooks are set by walks over the network
};

/// Model keypoints of each point's class: model_kps (num_classes, K, 3), labels (B, N) i64 in
/// [0, num_classes) -> (B, N, K, 3) (model_kps' dtype). Throws kg::Error on a bad shape or label.
Tensor model_keypoints_per_point(const Tensor& model_kps, const Tensor& labels);

/// Keypoint-graph embedding (paper eq. 4): vertices p̄_i = kp_i ⊕ m_i (6 channels), centre p̄_c = mean of the
/// vertices, edge input (p̄_i − p̄_c, p̄_i) (12 channels) -> shared Linear(12, out) -> Mish -> max over the
/// vertices. Parameters "linear.weight", "linear.bias".
class KeypointGraphEmbedding : public Module {
 public:
  struct Options {
    int64_t out = 64;
  };
  KeypointGraphEmbedding(const Options& opt, Generator& gen);
  /// kp: (B, N, K, 3) voted camera-frame keypoints, model: (B, N, K, 3) the class's model keypoints
  /// -> (B, out, N). Differentiable in both. Throws kg::Error when the shapes differ or are not (B, N, K, 3).
  Tensor forward(const Tensor& kp, const Tensor& model) const;
  const Options& options() const { return opt_; }

 private:
  Options opt_;
  Tensor weight_, bias_;
};

/// Local graph embedding (design.md): `layers` layers; layer l takes x_l (B, C_l, N) and
///   dense  = EdgeConv_dense(x_l, knn(x_l, k))                     over all N points,
///   sparse = EdgeConv_sparse(x_l[:, :, :M], knn(x_l[:, :, :M], k)) over the first M = N / sparse_ratio
///   points
///            (RandLA's random subsample), copied back to all points with the upsampling table,
///   x_{l+1} = Mish(BN(Conv1d(dense ⊕ sparse_up)))                 (1x1 fusion),
/// then the outputs x_1..x_L are concatenated -> Mish(BN(Conv1d(L·width -> out))).
/// Names: "layers.<l>.dense.*", "layers.<l>.sparse.*", "layers.<l>.fuse.weight", "layers.<l>.fuse_bn.*",
/// "mlp.weight", "mlp_bn.*". k-NN indices are constants for autograd.
class LocalGraphEmbedding : public Module {
 public:
  struct Options {
    int64_t in = 1;
    int64_t width = 64;  // channels of every layer's output
    int64_t layers = 3;
    int64_t k = 16;
    int64_t sparse_ratio = 4;  // M = N / sparse_ratio
    int64_t out = 128;
    double bn_momentum = 0.1;
  };
  LocalGraphEmbedding(const Options& opt, Generator& gen);
  /// x: (B, in, N); up_idx: (B, N, 1) i64 into [0, M) (nearest sparse point of every point) -> (B, out, N).
  /// Throws kg::Error on bad shapes, N / sparse_ratio < k, or an index outside [0, M).
  Tensor forward(const Tensor& x, const Tensor& up_idx) const;
  const Options& options() const { return opt_; }

 private:
  struct Layer {
    std::shared_ptr<EdgeConv> dense, sparse;
    std::shared_ptr<Conv1d> fuse;
    std::shared_ptr<BatchNorm1d> fuse_bn;
  };
  Options opt_;
  std::vector<Layer> layers_;
  std::shared_ptr<Conv1d> mlp_;
  std::shared_ptr<BatchNorm1d> mlp_bn_;
};

}  // namespace kg::nn::kgpose

// The attention module of KGpose's fusion and skip connections (paper eq. 1), per design.md:
//   X' = Mish(X + SA(CA(Conv(X ⊕ Y))))
// Conv: 1x1 convolution of the channel concatenation X ⊕ Y to X's channel count, then BatchNorm.
// CA: CBAM's channel gate (global avg- and max-pooled descriptors through one shared MLP C -> C/r -> C with
//     ReLU, summed, sigmoid; r = 16), scaling the channels.
// SA: CBAM's spatial gate (per-location channel mean and max -> conv to one map -> BatchNorm -> sigmoid),
//     scaling the locations. On images the conv is 7x7 (padding 3); on points a shared pointwise (1x1) conv,
//     because point order carries no neighbourhood.
#pragma once

#include <cstdint>
#include <memory>

#include "core/random.h"
#include "nn/batch_norm.h"
#include "nn/module.h"

namespace kg::nn::kgpose {

enum class FeatureKind {
  image,  // (B, C, H, W)
  point,  // (B, C, N)
};

/// The tensors of one attention block, as the functional core uses them (module handles, or test copies).
/// Shapes for X with C channels, Y with Cy, hidden h = max(C / reduction, 1), kernel k (1 on points):
///   conv_w (C, C + Cy, 1[, 1]); bn_*: (C); mlp0_w (h, C), mlp0_b (h); mlp2_w (C, h), mlp2_b (C);
///   sa_w (1, 2, k, k) on images, (1, 2, 1) on points; sa_bn_*: (1).
struct AttentionTensors {
  Tensor conv_w, bn_w, bn_b, bn_running_mean, bn_running_var;
  Tensor mlp0_w, mlp0_b, mlp2_w, mlp2_b;
  Tensor sa_w, sa_bn_w, sa_bn_b, sa_bn_running_mean, sa_bn_running_var;
  // The two BatchNorms' num_batches_tracked buffers (i64 scalars; Attention::forward counts them in
  // training).
  Tensor bn_num_batches_tracked, sa_bn_num_batches_tracked;
};

/// CBAM channel gate of z: (B, C, ...) -> gate (B, C, 1, ...) (z's rank, trailing dims 1) with values in (0,
/// 1): sigmoid(MLP(avg_L z) + MLP(max_L z)), L = all trailing positions. Differentiable in z and the MLP
/// tensors.
Tensor channel_gate(const Tensor& z, const Tensor& mlp0_w, const Tensor& mlp0_b, const Tensor& mlp2_w,
                    const Tensor& mlp2_b);

/// CBAM spatial gate of z: (B, C, H, W) (image; sa_w (1, 2, k, k), odd k, padding k/2) or (B, C, N) (point;
/// sa_w (1, 2, 1)) -> gate (B, 1, H, W) / (B, 1, N) in (0, 1): sigmoid(BN(conv([mean_C z, max_C z]))).
/// BatchNorm uses batch statistics (updating the running ones) when `training`. Throws kg::Error on a rank
/// that does not match `kind`.
Tensor spatial_gate(const Tensor& z, FeatureKind kind, const AttentionTensors& t, bool training,
                    double momentum, const BatchNormHooks& hooks = {});

/// The whole block: x: (B, C, spatial...), y: (B, Cy, same spatial...) -> (B, C, spatial...).
/// Throws kg::Error naming both shapes when the batch or spatial sizes of x and y differ, or the ranks do not
/// match `kind`. `hooks`: the reducer and momentum override of both batch norms (Attention passes those of
/// its "bn" layer; a walk over the network sets the same on every layer).
Tensor attention_forward(const Tensor& x, const Tensor& y, FeatureKind kind, const AttentionTensors& t,
                         bool training, double momentum, const BatchNormHooks& hooks = {});

struct AttentionOptions {
  int64_t x_channels = 1;      // C: channels of X and of the output
  int64_t y_channels = 1;      // Cy: channels of Y (any count)
  int64_t reduction = 16;      // CBAM's MLP reduction
  int64_t spatial_kernel = 7;  // image spatial-gate conv size (odd); points always use 1
  double bn_momentum = 0.1;    // PyTorch convention
};

/// The attention block as a module. Parameter names (PyTorch-style, as a torch port would register them):
///   conv.weight, bn.{weight,bias,running_mean,running_var,num_batches_tracked},
///   channel_gate.mlp.0.{weight,bias}, channel_gate.mlp.2.{weight,bias},
///   spatial_gate.conv.weight, spatial_gate.bn.{...}.
/// Convs have no bias (BatchNorm follows). Inits are PyTorch's defaults.
class Attention : public Module {
 public:
  /// Throws kg::Error on non-positive channel counts or reduction, or an even spatial_kernel.
  Attention(FeatureKind kind, const AttentionOptions& opt, Generator& gen);
  /// x: (B, C, H, W) / (B, C, N), y: (B, Cy, H, W) / (B, Cy, N) -> x's shape. See attention_forward.
  Tensor forward(const Tensor& x, const Tensor& y) const;
  Tensor operator()(const Tensor& x, const Tensor& y) const { return forward(x, y); }
  /// Handles to this module's tensors (share storage with the parameters).
  AttentionTensors tensors() const { return t_; }
  FeatureKind kind() const { return kind_; }
  const AttentionOptions& options() const { return opt_; }

 private:
  FeatureKind kind_;
  AttentionOptions opt_;
  AttentionTensors t_;
  std::shared_ptr<BatchNormBase> bn_;  // "bn": its hooks are the block's
};

/// Attention over image features (B, C, H, W): 7x7 spatial gate.
class ImageAttention : public Attention {
 public:
  ImageAttention(const AttentionOptions& opt, Generator& gen) : Attention(FeatureKind::image, opt, gen) {}
};

/// Attention over point features (B, C, N): pointwise spatial gate.
class PointAttention : public Attention {
 public:
  PointAttention(const AttentionOptions& opt, Generator& gen) : Attention(FeatureKind::point, opt, gen) {}
};

}  // namespace kg::nn::kgpose

// One stage of KGpose's RGB <-> point fusion (design.md "Fusion at each of FFB6D's 4 encoder and 3 decoder
// stages"; facts.md §3.4 for FFB6D's bidirectional fusion, §2.4 for the neighbour tables):
//   pixel->point (r2p): max over each point's K nearest pixels of the RGB features -> 1x1 conv (Cr -> Cp) +
//                       BN + ReLU                                                    -> (B, Cp, N)
//   point->pixel (p2r): max over each pixel's K nearest points of the point features -> 1x1 conv (Cp -> Cr) +
//                       BN + ReLU, reshaped                                          -> (B, Cr, H, W)
//   rgb'  = Attention_image(rgb, p2r),  pt' = Attention_point(pt, r2p)
//   rgbd  = Mish(BN(conv1x1(pt' ⊕ rgb' gathered at each point's nearest pixel r2p_idx[..., 0])))
// As in FFB6D, both directions read the pre-fusion features, pool first, then project.
#pragma once

#include <cstdint>
#include <memory>

#include "core/random.h"
#include "nn/batch_norm.h"
#include "nn/conv.h"
#include "nn/kgpose/attention.h"
#include "nn/module.h"

namespace kg::nn::kgpose {

/// Pixel->point max-gather: out[b, c, n] = max_k rgb[b, c, r2p_idx[b, n, k]] with the flat pixel index v·W +
/// u. rgb: (B, C, H, W) f32/f64, r2p_idx: (B, N, K) i64, K >= 1, values in [0, H·W) -> (B, C, N).
/// Differentiable in rgb (gradient to the first maximal neighbour). Throws kg::Error on bad ranks, dtype,
/// batch mismatch, K = 0 or an index outside [0, H·W).
Tensor pixel_to_point_max(const Tensor& rgb, const Tensor& r2p_idx);

/// Point->pixel max-gather: out[b, c, v, u] = max_k pt[b, c, p2r_idx[b, v·W + u, k]].
/// pt: (B, C, N), p2r_idx: (B, H·W, K) i64, K >= 1, values in [0, N) -> (B, C, H, W).
/// Differentiable in pt. Throws kg::Error on bad ranks, dtype, batch mismatch, p2r_idx.size(1) != H·W, K = 0,
/// non-positive H/W or an index outside [0, N).
Tensor point_to_pixel_max(const Tensor& pt, const Tensor& p2r_idx, int64_t H, int64_t W);

struct FusionStageOptions {
  int64_t rgb_channels = 1;    // Cr
  int64_t point_channels = 1;  // Cp
  int64_t rgbd_channels = 1;   // width of the stage's RGB-D feature
  int64_t reduction = 16;      // attention's CBAM reduction
  int64_t spatial_kernel = 7;  // image attention's spatial-gate kernel (odd)
  double bn_momentum = 0.1;    // PyTorch convention, for every BatchNorm of the stage
};

struct FusionOutput {
  Tensor rgb;   // rgb' (B, Cr, H, W)
  Tensor pt;    // pt'  (B, Cp, N)
  Tensor rgbd;  // (B, rgbd_channels, N)
};

/// One fusion stage. Children (state_dict prefixes):
///   r2p_conv (Conv1d Cr->Cp, no bias), r2p_bn (BatchNorm1d Cp),
///   p2r_conv (Conv1d Cp->Cr on the H·W pixels, no bias), p2r_bn (BatchNorm1d Cr),
///   rgb_att (ImageAttention x = Cr, y = Cr), pt_att (PointAttention x = Cp, y = Cp),
///   rgbd_conv (Conv1d Cp+Cr -> rgbd_channels, no bias), rgbd_bn (BatchNorm1d rgbd_channels).
class FusionStage : public Module {
 public:
  /// Throws kg::Error on non-positive channel counts (and what Attention throws on its options).
  FusionStage(const FusionStageOptions& opt, Generator& gen);
  /// rgb (B, Cr, H, W), pt (B, Cp, N), r2p_idx (B, N, K1) i64 into [0, H·W), p2r_idx (B, H·W, K2) i64 into
  /// [0, N) -> {rgb' (B, Cr, H, W), pt' (B, Cp, N), rgbd (B, rgbd_channels, N)}. The indices are constants
  /// for autograd. Throws kg::Error naming the shapes when channels or batch sizes do not match the options
  /// or each other, or on any bad index (see the max-gather helpers).
  FusionOutput forward(const Tensor& rgb, const Tensor& pt, const Tensor& r2p_idx,
                       const Tensor& p2r_idx) const;
  const FusionStageOptions& options() const { return opt_; }

  std::shared_ptr<Conv1d> r2p_conv, p2r_conv, rgbd_conv;
  std::shared_ptr<BatchNorm1d> r2p_bn, p2r_bn, rgbd_bn;
  std::shared_ptr<ImageAttention> rgb_att;
  std::shared_ptr<PointAttention> pt_att;

 private:
  FusionStageOptions opt_;
};

}  // namespace kg::nn::kgpose

// The RGB branch of FFB6D (models/cnn/pspnet.py as used by ffb6d.py): ResNet34 (stride 8) + PSP module +
// upsampling decoder to full resolution, with per-stage access for the fusion layers (facts.md §3.1).
// Module names follow PSPNet ("feats.", "psp.", "up_1.", "final.0.") so FFB6D weights map key for key.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <vector>

#include "core/random.h"
#include "nn/activation.h"
#include "nn/dropout.h"
#include "nn/kgpose/resnet34.h"
#include "nn/upsample.h"

namespace kg::nn {

/// PSPModule: for each bin size s, adaptive-avg-pool to s x s then a 1x1 conv (C -> C, no bias)
/// ("stages.i.1"), bilinearly resized back (align_corners = false, what F.upsample does); concatenated with
/// the input
/// ((len(sizes) + 1) C channels) -> 1x1 conv with bias ("bottleneck") -> ReLU. No BatchNorm.
class PspModule : public UnaryModule {
 public:
  PspModule(int64_t features, int64_t out_features, const std::vector<int64_t>& sizes, Generator& gen);
  /// x: (B, C, H, W) -> (B, out_features, H, W).
  Tensor forward(const Tensor& x) const override;
  std::shared_ptr<ModuleList> stages;  // each a Sequential(AdaptiveAvgPool2d, Conv2d)
  std::shared_ptr<Conv2d> bottleneck;
};

/// PSPUpsample: "conv" = Sequential(Upsample x2 bilinear align_corners=True, Conv2d 3x3 pad 1 with bias,
/// BatchNorm2d, PReLU with one shared slope).
class PspUpsample : public UnaryModule {
 public:
  PspUpsample(int64_t in, int64_t out, Generator& gen);
  /// x: (B, in, H, W) -> (B, out, 2H, 2W).
  Tensor forward(const Tensor& x) const override;
  std::shared_ptr<Sequential> conv;
};

struct RgbBranchOptions {
  /// Scales every channel count (64 -> 64 m in ResNet34, PSP 1024 m, decoder 256 m / 64 m). 1 is FFB6D.
  double width_mult = 1.0;
  double drop_1 = 0.3;   // Dropout2d after the PSP module
  double drop_2 = 0.15;  // Dropout2d after up_1 and up_2
  std::vector<int64_t> psp_sizes{1, 2, 3, 6};
  /// When not empty, the constructor load_backbone()s this file (ImageNet ResNet34 converted by
  /// scripts/convert_torchvision_resnet34.py); the config key naming it is the caller's.
  std::filesystem::path pretrained_backbone;
};

/// All stage outputs of one forward. For a (B, 3, H, W) input and m = width_mult (FFB6D at 480x640):
/// ds[0] 64m @ H/4 (120x160), ds[1] 128m @ H/8, ds[2] 512m @ H/8, ds[3] 1024m @ H/8 (60x80);
/// up[0] 256m @ H/4, up[1] 64m @ H/2, up[2] 64m @ H/2 (log-softmax over channels), up[3] 64m @ H (480x640,
/// log-softmax over channels). H and W need not be multiples of 8; the stride-2 layers round up as torch does
/// and the decoder doubles, so up[3] is (H', W') = 8 x the s8 size (= H, W when they are multiples of 8).
struct RgbFeatures {
  std::array<Tensor, 4> ds, up;
};

/// FFB6D's RGB encoder-decoder. The stage functions mirror ffb6d.py's cnn_pre_stages, cnn_ds_stages[i] and
/// cnn_up_stages[i] so that the fusion network can interleave them with the point branch:
///   pre = conv1, bn1, relu, maxpool;  ds0 = layer1;  ds1 = layer2;  ds2 = layer3, layer4;  ds3 = psp,
///   drop_1; up0 = up_1, drop_2;  up1 = up_2, drop_2;  up2 = final;  up3 = up_3, final
/// where final = (Conv2d 1x1 with bias, LogSoftmax over channels) is one module used twice (shared weights).
/// Input: the image as (B, 3, H, W) f32, normalised by the data pipeline (ImageNet mean/std, design.md).
class RgbBranch : public Module {
 public:
  RgbBranch(const RgbBranchOptions& opt, Generator& gen);

  Tensor pre(const Tensor& x) const;
  /// i in [0, 4). Throws kg::Error otherwise.
  Tensor ds_stage(int i, const Tensor& x) const;
  Tensor up_stage(int i, const Tensor& x) const;
  /// pre, ds0..3, up0..3 without fusion.
  RgbFeatures forward(const Tensor& x) const;

  /// Loads backbone weights (a file from scripts/convert_torchvision_resnet34.py, keys "conv1.weight", ...)
  /// into feats, strictly: every key must be present with the right shape (width_mult must be 1 for the
  /// ImageNet file). Throws kg::Error naming the file and the keys.
  void load_backbone(const std::filesystem::path& path);

  /// Channels of ds0..3 and up0..3 (64m, 128m, 512m, 1024m; 256m, 64m, 64m, 64m).
  std::array<int64_t, 4> ds_channels() const { return ds_channels_; }
  std::array<int64_t, 4> up_channels() const { return up_channels_; }

  std::shared_ptr<ResNet34> feats;
  std::shared_ptr<PspModule> psp;
  std::shared_ptr<Dropout2d> drop_1, drop_2;
  std::shared_ptr<PspUpsample> up_1, up_2, up_3;
  std::shared_ptr<Sequential> final_;  // registered as "final"

 private:
  std::array<int64_t, 4> ds_channels_{}, up_channels_{};
};

}  // namespace kg::nn

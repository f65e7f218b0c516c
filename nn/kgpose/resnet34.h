// ResNet34 backbone with torchvision's module names (conv1, bn1, layer1.0.conv1, layer2.0.downsample.0, ...),
// FFB6D's stride-8 variant (layer3/layer4 with stride 1 and no dilation, facts.md §3.1) and a width
// multiplier. The classifier (avgpool, fc) is not built: FFB6D never uses it.
#pragma once

#include <array>
#include <cstdint>
#include <memory>

#include "core/random.h"
#include "nn/batch_norm.h"
#include "nn/conv.h"
#include "nn/pool.h"
#include "nn/sequential.h"

namespace kg::nn {

/// torchvision BasicBlock: conv3x3(stride) - BN - ReLU - conv3x3 - BN, plus the identity or "downsample"
/// (conv1x1(stride) - BN, as "downsample.0" / "downsample.1"), then ReLU.
class BasicBlock : public UnaryModule {
 public:
  /// downsample is built when stride != 1 or in != planes (torchvision's rule).
  BasicBlock(int64_t in, int64_t planes, int64_t stride, Generator& gen);
  /// x: (B, in, H, W) -> (B, planes, H / stride, W / stride) (ceil for odd sizes, as torch).
  Tensor forward(const Tensor& x) const override;

  std::shared_ptr<Conv2d> conv1, conv2;
  std::shared_ptr<BatchNorm2d> bn1, bn2;
  std::shared_ptr<Sequential> downsample;  // null when the identity is used
};

struct ResNet34Options {
  /// Channels of conv1/layer1; layers 2-4 have 2x, 4x, 8x. torchvision's ResNet34 is 64.
  int64_t base_width = 64;
  /// false: FFB6D's encoder (layer3 and layer4 with stride 1: output stride 8). true: torchvision's strides
  /// (output stride 32), for checking against torchvision itself.
  bool torchvision_strides = false;
};

/// ResNet34 trunk: conv1 (7x7/2, no bias) - bn1 - ReLU - maxpool (3x3/2, pad 1) - layer1..layer4 with
/// [3, 4, 6, 3] BasicBlocks. Weights are initialised as torchvision does (kaiming_normal fan_out for convs,
/// BN weight 1 / bias 0); load ImageNet weights with load_weights() on a file made by
/// scripts/convert_torchvision_resnet34.py.
class ResNet34 : public UnaryModule {
 public:
  ResNet34(const ResNet34Options& opt, Generator& gen);
  /// conv1 - bn1 - relu - maxpool. x: (B, 3, H, W) -> (B, w, H/4, W/4) (torch's floor/ceil rules; any H, W >=
  /// 1).
  Tensor stem(const Tensor& x) const;
  /// Everything: (B, 3, H, W) -> (B, 8w, H/8, W/8) (FFB6D) or (B, 8w, H/32, W/32) (torchvision strides).
  Tensor forward(const Tensor& x) const override;
  /// Output channels of layer1..layer4: w, 2w, 4w, 8w.
  std::array<int64_t, 4> channels() const;
  const ResNet34Options& options() const { return opt_; }

  std::shared_ptr<Conv2d> conv1;
  std::shared_ptr<BatchNorm2d> bn1;
  std::array<std::shared_ptr<Sequential>, 4> layers;  // "layer1" .. "layer4"

 private:
  ResNet34Options opt_;
};

}  // namespace kg::nn

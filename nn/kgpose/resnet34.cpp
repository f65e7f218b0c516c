// ResNet34 backbone (torchvision names, FFB6D strides).
#include "nn/kgpose/resnet34.h"

#include "core/ops.h"
#include "nn/init.h"

namespace kg::nn {

namespace {
// torchvision initialises every conv with kaiming_normal_(mode="fan_out", nonlinearity="relu").
std::shared_ptr<Conv2d> make_conv(int64_t in, int64_t out, int64_t k, int64_t stride, int64_t pad,
                                  Generator& gen) {
  auto c = std::make_shared<Conv2d>(Conv2d::Options{in, out, k, stride, pad, 1, false}, gen);
  NoGradGuard ng;
  copy_(c->weight, init::kaiming_normal(c->weight.shape(), gen, 0.0, init::FanMode::fan_out, "relu"));
  return c;
}
std::shared_ptr<BatchNorm2d> make_bn(int64_t c) {
  BatchNorm2d::Options o;
  o.num_features = c;
  return std::make_shared<BatchNorm2d>(o);
}
}  // namespace

BasicBlock::BasicBlock(int64_t in, int64_t planes, int64_t stride, Generator& gen) {
  conv1 = register_module("conv1", make_conv(in, planes, 3, stride, 1, gen));
  bn1 = register_module("bn1", make_bn(planes));
  conv2 = register_module("conv2", make_conv(planes, planes, 3, 1, 1, gen));
  bn2 = register_module("bn2", make_bn(planes));
  if (stride != 1 || in != planes) {
    downsample = register_module("downsample", std::make_shared<Sequential>());
    downsample->push_back(make_conv(in, planes, 1, stride, 0, gen));
    downsample->push_back(make_bn(planes));
  }
}

Tensor BasicBlock::forward(const Tensor& x) const {
  Tensor out = relu(bn1->forward(conv1->forward(x)));
  out = bn2->forward(conv2->forward(out));
  return relu(add(out, downsample ? downsample->forward(x) : x));
}

ResNet34::ResNet34(const ResNet34Options& o, Generator& gen) : opt_(o) {
  KG_CHECK(o.base_width >= 1, "ResNet34: base_width must be >= 1, got ", o.base_width);
  const int64_t w = o.base_width;
  conv1 = register_module("conv1", make_conv(3, w, 7, 2, 3, gen));
  bn1 = register_module("bn1", make_bn(w));
  const std::array<int64_t, 4> blocks{3, 4, 6, 3};
  const std::array<int64_t, 4> strides =
      o.torchvision_strides ? std::array<int64_t, 4>{1, 2, 2, 2} : std::array<int64_t, 4>{1, 2, 1, 1};
  int64_t in = w;
  for (int i = 0; i < 4; ++i) {
    const int64_t planes = w << i;
    layers[i] = register_module("layer" + std::to_string(i + 1), std::make_shared<Sequential>());
    for (int64_t b = 0; b < blocks[i]; ++b) {
      layers[i]->push_back(std::make_shared<BasicBlock>(in, planes, b == 0 ? strides[i] : 1, gen));
      in = planes;
    }
  }
}

Tensor ResNet34::stem(const Tensor& x) const {
  KG_CHECK(x.dim() == 4 && x.size(1) == 3, "ResNet34: expected an image (B, 3, H, W), got ",
           shape_str(x.shape()));
  return max_pool2d(relu(bn1->forward(conv1->forward(x))), pool2d(3, 2, 1));
}

Tensor ResNet34::forward(const Tensor& x) const {
  Tensor y = stem(x);
  for (const auto& l : layers) y = l->forward(y);
  return y;
}

std::array<int64_t, 4> ResNet34::channels() const {
  const int64_t w = opt_.base_width;
  return {w, 2 * w, 4 * w, 8 * w};
}

}  // namespace kg::nn

// FFB6D's RGB branch: PSP module, PSPUpsample and the staged encoder-decoder.
#include "nn/kgpose/pspnet.h"

#include <cmath>

#include "core/ops.h"

namespace kg::nn {

PspModule::PspModule(int64_t features, int64_t out_features, const std::vector<int64_t>& sizes,
                     Generator& gen) {
  KG_CHECK(!sizes.empty(), "PspModule: no bin sizes");
  stages = register_module("stages", std::make_shared<ModuleList>());
  for (int64_t s : sizes) {
    KG_CHECK(s >= 1, "PspModule: bin size must be >= 1, got ", s);
    auto seq = std::make_shared<Sequential>();
    seq->push_back(std::make_shared<AdaptiveAvgPool2d>(s, s));
    seq->push_back(std::make_shared<Conv2d>(Conv2d::Options{features, features, 1, 1, 0, 1, false}, gen));
    stages->push_back(seq);
  }
  const int64_t cat_ch = features * static_cast<int64_t>(sizes.size() + 1);
  bottleneck =
      register_module("bottleneck", std::make_shared<Conv2d>(Conv2d::Options{cat_ch, out_features, 1}, gen));
}

Tensor PspModule::forward(const Tensor& x) const {
  KG_CHECK(x.dim() == 4, "PspModule: expected (B, C, H, W), got ", shape_str(x.shape()));
  const int64_t h = x.size(2), w = x.size(3);
  std::vector<Tensor> priors;
  for (int64_t i = 0; i < stages->size(); ++i)
    priors.push_back(upsample_bilinear2d(stages->at<Sequential>(i)->forward(x), h, w, false));
  priors.push_back(x);
  return relu(bottleneck->forward(cat(priors, 1)));
}

PspUpsample::PspUpsample(int64_t in, int64_t out, Generator& gen) {
  conv = register_module("conv", std::make_shared<Sequential>());
  conv->push_back(std::make_shared<Upsample>(Upsample::Options{2, Upsample::Mode::bilinear, true}));
  conv->push_back(std::make_shared<Conv2d>(Conv2d::Options{in, out, 3, 1, 1}, gen));
  BatchNorm2d::Options bo;
  bo.num_features = out;
  conv->push_back(std::make_shared<BatchNorm2d>(bo));
  conv->push_back(std::make_shared<PReLU>());
}

Tensor PspUpsample::forward(const Tensor& x) const { return conv->forward(x); }

RgbBranch::RgbBranch(const RgbBranchOptions& o, Generator& gen) {
  KG_CHECK(o.width_mult > 0, "RgbBranch: width_mult must be > 0, got ", o.width_mult);
  auto ch = [&](int64_t c) {
    return std::max<int64_t>(1, static_cast<int64_t>(std::lround(static_cast<double>(c) * o.width_mult)));
  };
  ResNet34Options ro;
  ro.base_width = ch(64);
  feats = register_module("feats", std::make_shared<ResNet34>(ro, gen));
  const auto rc = feats->channels();
  psp = register_module("psp", std::make_shared<PspModule>(rc[3], ch(1024), o.psp_sizes, gen));
  drop_1 = register_module("drop_1", std::make_shared<Dropout2d>(o.drop_1, gen));
  up_1 = register_module("up_1", std::make_shared<PspUpsample>(ch(1024), ch(256), gen));
  up_2 = register_module("up_2", std::make_shared<PspUpsample>(ch(256), ch(64), gen));
  up_3 = register_module("up_3", std::make_shared<PspUpsample>(ch(64), ch(64), gen));
  drop_2 = register_module("drop_2", std::make_shared<Dropout2d>(o.drop_2, gen));
  final_ = register_module("final", std::make_shared<Sequential>());
  final_->push_back(std::make_shared<Conv2d>(Conv2d::Options{ch(64), ch(64), 1}, gen));
  final_->push_back(std::make_shared<LogSoftmax>(1));
  ds_channels_ = {rc[0], rc[1], rc[3], ch(1024)};
  up_channels_ = {ch(256), ch(64), ch(64), ch(64)};
  if (!o.pretrained_backbone.empty()) load_backbone(o.pretrained_backbone);
}

Tensor RgbBranch::pre(const Tensor& x) const { return feats->stem(x); }

Tensor RgbBranch::ds_stage(int i, const Tensor& x) const {
  switch (i) {
    case 0: return feats->layers[0]->forward(x);
    case 1: return feats->layers[1]->forward(x);
    case 2: return feats->layers[3]->forward(feats->layers[2]->forward(x));
    case 3: return drop_1->forward(psp->forward(x));
    default: KG_FAIL("RgbBranch::ds_stage: stage ", i, " out of range [0, 4)");
  }
}

Tensor RgbBranch::up_stage(int i, const Tensor& x) const {
  switch (i) {
    case 0: return drop_2->forward(up_1->forward(x));
    case 1: return drop_2->forward(up_2->forward(x));
    case 2: return final_->forward(x);
    case 3: return final_->forward(up_3->forward(x));
    default: KG_FAIL("RgbBranch::up_stage: stage ", i, " out of range [0, 4)");
  }
}

RgbFeatures RgbBranch::forward(const Tensor& x) const {
  RgbFeatures f;
  Tensor y = pre(x);
  for (int i = 0; i < 4; ++i) y = f.ds[i] = ds_stage(i, y);
  for (int i = 0; i < 4; ++i) y = f.up[i] = up_stage(i, y);
  return f;
}

void RgbBranch::load_backbone(const std::filesystem::path& path) { feats->load_weights(path, true); }

}  // namespace kg::nn

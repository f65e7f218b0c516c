// RGB branch: ResNet34 names vs torchvision, torchvision/FFB6D parity from the committed fixture, stage
// shapes, gradients to every parameter.
#include <gtest/gtest.h>

#include <map>
#include <sstream>

#include "core/ops.h"
#include "nn/kgpose/pspnet.h"
#include "nn_test_util.h"
#include "test_util.h"

namespace kg::nn {
namespace {

// Tolerance for the fp32 parity checks: max |ours - torch| relative to max |torch| over the tensor. The two
// sides sum the 3x3 / 7x7 products in different orders, through 36 conv layers.
constexpr double kParityTol = 2e-5;

TEST(NnResnet34, FullWidthKeysAndShapesEqualConvertedTorchvision) {
  MetadataMap meta;
  test::load_nn_fixture("nn_resnet34.safetensors", &meta);
  ASSERT_TRUE(meta.count("full_resnet34_keys"));
  Generator gen(1);
  ResNet34 net(ResNet34Options{}, gen);
  // Parameters then buffers per module in torch's order; compare as sets of "key:shape".
  std::vector<std::string> mine, theirs;
  for (const auto& [k, t] : net.state_dict()) {
    std::string s = k + ":";
    for (size_t i = 0; i < t.shape().size(); ++i) s += (i ? "," : "") + std::to_string(t.shape()[i]);
    mine.push_back(s);
  }
  std::stringstream ss(meta["full_resnet34_keys"]);
  std::string item;
  while (std::getline(ss, item, ';')) theirs.push_back(item);
  std::sort(mine.begin(), mine.end());
  std::sort(theirs.begin(), theirs.end());
  EXPECT_EQ(mine, theirs);
  EXPECT_EQ(mine.size(), 216u);               // conv1 + bn1 (6), 16 blocks x 12, 3 downsamples x 6
  EXPECT_EQ(net.num_parameters(), 21284672);  // torchvision's 21,797,672 minus fc (513,000)
}

TEST(NnResnet34, MatchesTorchvisionWithConvertedWeights) {
  const TensorMap fx = test::load_nn_fixture("nn_resnet34.safetensors");
  const TensorMap w = test::with_prefix(fx, "w.feats.");
  Generator gen(2);
  for (bool tv_strides : {true, false}) {
    ResNet34Options o;
    o.base_width = 8;
    o.torchvision_strides = tv_strides;
    ResNet34 net(o, gen);
    net.load_state_dict(w, true, "nn_resnet34.safetensors");
    net.eval();
    NoGradGuard ng;
    Tensor y = net.forward(fx.at("x"));
    const Tensor& ref = fx.at(tv_strides ? "tv_features" : "ffb6d_features");
    ASSERT_EQ(y.shape(), ref.shape());
    EXPECT_LT(test::rel_max_err(y, ref), kParityTol)
        << (tv_strides ? "torchvision strides" : "FFB6D strides");
  }
}

TEST(NnResnet34, TrainingStepGradientsMatchTorchvision) {
  const TensorMap fx = test::load_nn_fixture("nn_resnet34.safetensors");
  Generator gen(7);
  ResNet34Options o;
  o.base_width = 8;
  ResNet34 net(o, gen);
  net.load_state_dict(test::with_prefix(fx, "w.feats."), true, "nn_resnet34.safetensors");
  Tensor x = fx.at("x").clone().set_requires_grad();
  Tensor y = net.forward(x);  // training mode: batch statistics
  EXPECT_LT(test::rel_max_err(y, fx.at("train_features")), kParityTol);
  sum(mul(y, fx.at("train_g"))).backward();
  // The reference is torch's f64 step. Torch's own f32 gradients are up to 5e-4 off, ours up to 5e-3 (the
  // same graph run with our f64 ops matches torch's f64 to 1e-14, and each f32 conv / BatchNorm alone is
  // within 2-6e-7 of f64). The gap is a discontinuity at this fixture's input, not accumulated rounding:
  // scaling the input by (1 + 1e-7 noise) brings every gradient to 2-6e-6 with one seed, so some
  // pre-activation sits within f32 rounding of a ReLU kink in layer4.0/4.1 and our rounding falls on the
  // other side. Hence the bound 1e-2.
  auto check = [&](const Tensor& ours, const std::string& key) {
    const double e_ours = test::rel_max_err(ours, fx.at("train_grad64" + key));
    const double e_torch = test::rel_max_err(fx.at("train_grad32" + key), fx.at("train_grad64" + key));
    EXPECT_LE(e_ours, 1e-2) << key << ": ours " << e_ours << ", torch f32 " << e_torch;
  };
  check(x.grad(), "_x");
  std::map<std::string, Tensor> params;
  for (const auto& [k, p] : net.named_parameters()) params.emplace(k, p);
  const TensorMap gref = test::with_prefix(fx, "train_grad64.");
  ASSERT_EQ(gref.size(), 8u);
  for (const auto& [k, g] : gref) {
    ASSERT_TRUE(params.count(k)) << k;
    ASSERT_TRUE(params.at(k).grad().defined()) << k;
    check(params.at(k).grad(), "." + k);
  }
}

TEST(NnRgbBranch, EveryStageMatchesThePyTorchRestatement) {
  const TensorMap fx = test::load_nn_fixture("nn_resnet34.safetensors");
  Generator gen(3);
  RgbBranchOptions o;
  o.width_mult = 0.125;
  RgbBranch net(o, gen);
  net.load_state_dict(test::with_prefix(fx, "w."), true, "nn_resnet34.safetensors");
  net.eval();
  NoGradGuard ng;
  RgbFeatures f = net.forward(fx.at("x"));
  for (int i = 0; i < 4; ++i) {
    const Tensor& rd = fx.at("rgb_ds" + std::to_string(i));
    const Tensor& ru = fx.at("rgb_up" + std::to_string(i));
    ASSERT_EQ(f.ds[i].shape(), rd.shape()) << i;
    ASSERT_EQ(f.up[i].shape(), ru.shape()) << i;
    EXPECT_LT(test::rel_max_err(f.ds[i], rd), kParityTol) << "ds" << i;
    EXPECT_LT(test::rel_max_err(f.up[i], ru), kParityTol) << "up" << i;
  }
}

TEST(NnRgbBranch, LoadBackboneFromConvertedFileAndRejectWrongWidth) {
  const TensorMap fx = test::load_nn_fixture("nn_resnet34.safetensors");
  const auto dir = test::fresh_temp_dir("backbone");
  save_safetensors(dir / "r34.safetensors", test::with_prefix(fx, "w.feats."));
  Generator gen(4);
  RgbBranchOptions o;
  o.width_mult = 0.125;
  RgbBranch small(o, gen);
  small.load_backbone(dir / "r34.safetensors");
  EXPECT_TRUE(test::all_close(small.feats->conv1->weight, fx.at("w.feats.conv1.weight"), 0, 0));
  o.pretrained_backbone = dir / "r34.safetensors";  // the same through the option
  RgbBranch from_option(o, gen);
  EXPECT_TRUE(test::all_close(from_option.feats->layers[3]->at<BasicBlock>(2)->bn2->running_var,
                              fx.at("w.feats.layer4.2.bn2.running_var"), 0, 0));
  o.pretrained_backbone.clear();
  o.width_mult = 0.25;
  RgbBranch wrong(o, gen);
  try {
    wrong.load_backbone(dir / "r34.safetensors");
    FAIL() << "no throw";
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("r34.safetensors"), std::string::npos) << msg;
    EXPECT_NE(msg.find("conv1.weight (expected (16, 3, 7, 7), got (8, 3, 7, 7))"), std::string::npos) << msg;
  }
  std::filesystem::remove_all(dir);
}

TEST(NnRgbBranch, FullScaleStageShapesAt480x640) {
  Generator gen(5);
  RgbBranch net(RgbBranchOptions{}, gen);
  net.eval();
  NoGradGuard ng;
  RgbFeatures f = net.forward(randn({1, 3, 480, 640}, gen));
  const std::array<Shape, 4> ds{Shape{1, 64, 120, 160}, Shape{1, 128, 60, 80}, Shape{1, 512, 60, 80},
                                Shape{1, 1024, 60, 80}};
  const std::array<Shape, 4> up{Shape{1, 256, 120, 160}, Shape{1, 64, 240, 320}, Shape{1, 64, 240, 320},
                                Shape{1, 64, 480, 640}};
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(f.ds[i].shape(), ds[i]) << "ds" << i;
    EXPECT_EQ(f.up[i].shape(), up[i]) << "up" << i;
  }
  // The last stage is a log-softmax over channels: exp sums to 1 per pixel.
  Tensor s = sum(exp(f.up[3].slice(2, 0, 2)), {1});
  EXPECT_TRUE(test::all_close(s, ones_like(s), 1e-4, 1e-4));
  EXPECT_EQ(net.ds_channels(), (std::array<int64_t, 4>{64, 128, 512, 1024}));
}

TEST(NnRgbBranch, SmallScaleAnySizeAndGradientsReachEveryParameter) {
  Generator gen(6);
  RgbBranchOptions o;
  o.width_mult = 0.125;
  RgbBranch net(o, gen);
  // 40 x 56 is a multiple of 8; the output is full resolution.
  Tensor x = randn({2, 3, 40, 56}, gen);
  RgbFeatures f = net.forward(x);
  EXPECT_EQ(f.ds[3].shape(), (Shape{2, 128, 5, 7}));
  EXPECT_EQ(f.up[3].shape(), (Shape{2, 8, 40, 56}));
  const Tensor g = randn(f.up[3].shape(), gen);
  sum(mul(f.up[3], g)).backward();
  for (const auto& [k, p] : net.named_parameters()) {
    ASSERT_TRUE(p.grad().defined()) << k;
    EXPECT_TRUE(isfinite(p.grad()).to_vector<double>() == std::vector<double>(p.numel(), 1.0)) << k;
  }
  // In training mode a conv bias right before BatchNorm has a zero gradient in exact arithmetic (the batch
  // mean removes it), so check that every gradient is non-zero in eval mode.
  net.zero_grad();
  net.eval();
  sum(mul(net.forward(x).up[3], g)).backward();
  for (const auto& [k, p] : net.named_parameters()) {
    ASSERT_TRUE(p.grad().defined()) << k;
    EXPECT_GT(sum(abs(p.grad())).item(), 0.0) << k;
  }
  // Sizes that are not multiples of 8 work too (torch's rounding): 37 x 50 -> s8 5 x 7 -> 40 x 56.
  NoGradGuard ng;
  EXPECT_EQ(net.forward(randn({1, 3, 37, 50}, gen)).up[3].shape(), (Shape{1, 8, 40, 56}));
  EXPECT_THROW(net.forward(randn({1, 4, 32, 32}, gen)), Error);
  EXPECT_THROW(net.ds_stage(4, randn({1, 8, 8, 8}, gen)), Error);
}

}  // namespace
}  // namespace kg::nn

// RandLA-Net: block parity (eval, training + gradients, running stats) and whole-network parity against the
// PyTorch re-statement in scripts/gen_nn_fixtures.py; names; shapes at 12,800 points; gradients; table
// errors.
#include <gtest/gtest.h>

#include "core/ops.h"
#include "nn/kgpose/randla_net.h"
#include "nn_test_util.h"
#include "test_util.h"

namespace kg::nn {
namespace {

constexpr double kParityTol = 2e-5;  // max |ours - torch| / max |torch|, fp32

// Random neighbour tables of a pyramid N, N/4, ... (valid indices; the network does not need true k-NN).
RandlaInputs random_inputs(const RandlaConfig& c, int64_t B, int64_t N, Generator& gen) {
  RandlaInputs in;
  in.features = randn({B, c.in_c, N}, gen);
  int64_t n = N;
  for (int64_t i = 0; i < c.num_layers; ++i) {
    const int64_t m = n / c.sub_sampling_ratio[i];
    in.xyz.push_back(rand({B, n, 3}, gen));
    std::vector<int64_t> nb(static_cast<size_t>(B * n * c.k_n)), ip(static_cast<size_t>(B * n));
    for (auto& v : nb) v = static_cast<int64_t>(gen.randint(static_cast<uint64_t>(n)));
    for (auto& v : ip) v = static_cast<int64_t>(gen.randint(static_cast<uint64_t>(m)));
    Tensor neigh = from_vector(nb, {B, n, c.k_n});
    in.neigh_idx.push_back(neigh);
    in.sub_idx.push_back(neigh.slice(1, 0, m).contiguous());
    in.interp_idx.push_back(from_vector(ip, {B, n, 1}));
    n = m;
  }
  return in;
}

TEST(NnRandla, BlockMatchesPyTorchInEvalAndTrainingWithGradients) {
  const TensorMap fx = test::load_nn_fixture("nn_randla.safetensors");
  Generator gen(1);
  SharedMlp::Options base;  // FFB6D's eps 1e-6, momentum 0.99
  DilatedResBlock blk(8, 32, base, gen);
  blk.load_state_dict(test::with_prefix(fx, "blk_w."), true, "nn_randla.safetensors");
  const Tensor& xyz = fx.at("blk_xyz");
  const Tensor& idx = fx.at("blk_neigh_idx");
  {
    blk.eval();
    NoGradGuard ng;
    Tensor y = blk.forward(fx.at("blk_feature"), xyz, idx);
    ASSERT_EQ(y.shape(), fx.at("blk_eval_out").shape());
    EXPECT_LT(test::rel_max_err(y, fx.at("blk_eval_out")), kParityTol);
  }
  blk.train();
  Tensor f = fx.at("blk_feature").clone().set_requires_grad();
  Tensor y = blk.forward(f, xyz, idx);
  EXPECT_LT(test::rel_max_err(y, fx.at("blk_train_out")), kParityTol);
  sum(mul(y, fx.at("blk_train_g"))).backward();
  EXPECT_LT(test::rel_max_err(f.grad(), fx.at("blk_train_grad_feature")), 1e-4);
  const TensorMap gref = test::with_prefix(fx, "blk_train_grad.");
  const auto params = blk.named_parameters();
  ASSERT_EQ(params.size(), gref.size());
  for (const auto& [k, p] : params) {
    ASSERT_TRUE(gref.count(k)) << k;
    ASSERT_TRUE(p.grad().defined()) << k;
    EXPECT_LT(test::rel_max_err(p.grad(), gref.at(k)), 1e-4) << k;
  }
  // Running statistics after one training step (momentum 0.99) and the batch counter.
  const TensorMap after = test::with_prefix(fx, "blk_train_after.");
  const TensorMap sd = blk.state_dict();
  ASSERT_FALSE(after.empty());
  for (const auto& [k, v] : after) {
    if (v.dtype() == DType::i64)
      EXPECT_EQ(sd.at(k).item<int64_t>(), v.item<int64_t>()) << k;
    else
      EXPECT_LT(test::rel_max_err(sd.at(k), v), 1e-5) << k;
  }
}

TEST(NnRandla, EncoderDecoderMatchesPyTorchOnRealKnnTables) {
  const TensorMap fx = test::load_nn_fixture("nn_randla.safetensors");
  RandlaConfig c;
  c.d_out = {8, 16, 32, 64};
  c.num_points = 2048;
  Generator gen(2);
  RandlaNet net(c, gen);
  net.load_state_dict(test::with_prefix(fx, "net_w."), true, "nn_randla.safetensors");
  net.eval();
  RandlaInputs in;
  in.features = fx.at("net_features");
  for (int i = 0; i < 4; ++i) {
    const std::string s = std::to_string(i);
    in.xyz.push_back(fx.at("net_xyz" + s));
    in.neigh_idx.push_back(fx.at("net_neigh" + s));
    in.sub_idx.push_back(fx.at("net_sub" + s));
    in.interp_idx.push_back(fx.at("net_interp" + s));
  }
  NoGradGuard ng;
  RandlaFeatures f = net.forward(in);
  // FFB6D's f_encoder_list = [enc0, sampled0..3].
  EXPECT_LT(test::rel_max_err(f.enc[0], fx.at("net_enclist0")), kParityTol);
  for (int i = 0; i < 4; ++i)
    EXPECT_LT(test::rel_max_err(f.sampled[i], fx.at("net_enclist" + std::to_string(i + 1))), kParityTol) << i;
  for (int j = 0; j < 4; ++j) {
    const Tensor& ref = fx.at("net_dec" + std::to_string(j));
    ASSERT_EQ(f.dec[j].shape(), ref.shape()) << j;
    EXPECT_LT(test::rel_max_err(f.dec[j], ref), kParityTol) << "dec" << j;
  }
}

TEST(NnRandla, ParameterNamesFollowFfb6d) {
  Generator gen(3);
  RandlaNet net(RandlaConfig{}, gen);
  const TensorMap sd = net.state_dict();
  for (const char* k :
       {"fc0.conv.weight", "fc0.bn.bn.running_var", "dilated_res_blocks.0.mlp1.conv.weight",
        "dilated_res_blocks.0.lfa.mlp1.bn.bn.weight", "dilated_res_blocks.3.lfa.att_pooling_2.fc.weight",
        "dilated_res_blocks.3.lfa.att_pooling_2.mlp.conv.weight", "dilated_res_blocks.2.shortcut.bn.bn.bias",
        "decoder_blocks.3.conv.weight", "decoder_blocks.0.bn.bn.num_batches_tracked"})
    EXPECT_TRUE(sd.count(k)) << k;
  EXPECT_EQ(sd.at("fc0.conv.weight").shape(), (Shape{8, 9, 1}));
  EXPECT_EQ(sd.at("decoder_blocks.0.conv.weight").shape(), (Shape{256, 768, 1, 1}));
  EXPECT_EQ(sd.at("decoder_blocks.3.conv.weight").shape(), (Shape{64, 128, 1, 1}));
  EXPECT_EQ(net.ds_channels(), (std::vector<int64_t>{64, 128, 256, 512}));
  EXPECT_EQ(net.up_channels(), (std::vector<int64_t>{256, 128, 64, 64}));
  for (const auto& [k, v] : sd)
    EXPECT_EQ(k.find(".bias") != std::string::npos && k.find(".conv.") != std::string::npos, false) << k;
}

TEST(NnRandla, FullScaleShapesAt12800Points) {
  RandlaConfig c;
  Generator gen(4);
  RandlaNet net(c, gen);
  net.eval();
  RandlaInputs in = random_inputs(c, 1, 12800, gen);
  NoGradGuard ng;
  RandlaFeatures f = net.forward(in);
  const std::vector<Shape> enc{{1, 64, 12800}, {1, 128, 3200}, {1, 256, 800}, {1, 512, 200}};
  const std::vector<Shape> smp{{1, 64, 3200}, {1, 128, 800}, {1, 256, 200}, {1, 512, 50}};
  const std::vector<Shape> dec{{1, 256, 200}, {1, 128, 800}, {1, 64, 3200}, {1, 64, 12800}};
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(f.enc[i].shape(), enc[i]) << i;
    EXPECT_EQ(f.sampled[i].shape(), smp[i]) << i;
    EXPECT_EQ(f.dec[i].shape(), dec[i]) << i;
  }
}

TEST(NnRandla, SmallScaleGradientsReachEveryParameter) {
  RandlaConfig c;
  Generator gen(5);
  RandlaNet net(c, gen);
  RandlaInputs in = random_inputs(c, 2, 512, gen);
  net.forward(in);  // training step: running stats become non-trivial
  net.eval();
  RandlaFeatures f = net.forward(in);
  sum(mul(f.dec[3], randn(f.dec[3].shape(), gen))).backward();
  for (const auto& [k, p] : net.named_parameters()) {
    ASSERT_TRUE(p.grad().defined()) << k;
    EXPECT_GT(sum(abs(p.grad())).item(), 0.0) << k;
  }
}

TEST(NnRandla, RandomSampleIsMaxOverNeighboursAndInterpolationCopies) {
  Tensor feat = from_vector({1.f, 5.f, 2.f, 4.f, -1.f, -3.f, 0.f, 7.f}, {1, 2, 4});
  Tensor sub = from_vector(std::vector<int64_t>{0, 2, 3, 1}, {1, 2, 2});
  EXPECT_TRUE(
      test::all_close(RandlaNet::random_sample(feat, sub), from_vector({2.f, 5.f, 0.f, 7.f}, {1, 2, 2})));
  Tensor coarse = from_vector({1.f, 2.f, 3.f, 4.f}, {1, 2, 2});
  Tensor interp = from_vector(std::vector<int64_t>{1, 1, 0}, {1, 3, 1});
  EXPECT_TRUE(test::all_close(RandlaNet::nearest_interpolation(coarse, interp),
                              from_vector({2.f, 2.f, 1.f, 4.f, 4.f, 3.f}, {1, 2, 3})));
  // LocSE channel order: [dist, p_i - p_k, p_i, p_k].
  Tensor xyz = from_vector({0.f, 0.f, 0.f, 3.f, 4.f, 0.f}, {1, 2, 3});
  Tensor nb = from_vector(std::vector<int64_t>{1, 0}, {1, 2, 1});
  Tensor enc = relative_pos_encoding(xyz, nb);
  ASSERT_EQ(enc.shape(), (Shape{1, 10, 2, 1}));
  EXPECT_TRUE(test::all_close(enc.select(2, 0).flatten(),
                              from_vector({5.f, -3.f, -4.f, 0.f, 0.f, 0.f, 0.f, 3.f, 4.f, 0.f}, {10})));
}

TEST(NnRandla, BadTablesAreReportedByName) {
  RandlaConfig c;
  c.d_out = {8, 16, 32, 64};
  Generator gen(6);
  RandlaNet net(c, gen);
  RandlaInputs in = random_inputs(c, 1, 256, gen);
  RandlaInputs bad = in;
  bad.neigh_idx.pop_back();
  EXPECT_THROW(net.forward(bad), Error);
  bad = in;
  bad.sub_idx[1] = bad.sub_idx[1].slice(1, 0, 3).contiguous();
  try {
    net.forward(bad);
    FAIL() << "no throw";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("sub_idx[1]"), std::string::npos) << e.what();
  }
  bad = in;
  bad.features = randn({1, 6, 256}, gen);
  EXPECT_THROW(net.forward(bad), Error);
  bad = in;
  bad.neigh_idx[0] = full({1, 256, 16}, 999.0, DType::i64);
  EXPECT_THROW(net.forward(bad), Error);
}

}  // namespace
}  // namespace kg::nn

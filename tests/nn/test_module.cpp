// nn::Module, layers and initialisers: names, state_dict round trip and errors, train/eval, init statistics.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstring>

#include "core/ops.h"
#include "nn/activation.h"
#include "nn/batch_norm.h"
#include "nn/conv.h"
#include "nn/dropout.h"
#include "nn/init.h"
#include "nn/linear.h"
#include "nn/sequential.h"
#include "nn_test_util.h"
#include "test_util.h"

namespace kg::nn {
namespace {

// A small two-level network: fc (Linear), seq.0 (Conv1d), seq.1 (BatchNorm1d), seq.2 (ReLU).
class Toy : public Module {
 public:
  explicit Toy(Generator& gen) {
    fc = register_module("fc", std::make_shared<Linear>(Linear::Options{4, 3}, gen));
    seq = register_module("seq", std::make_shared<Sequential>());
    seq->push_back(std::make_shared<Conv1d>(Conv1d::Options{3, 5}, gen));
    BatchNorm1d::Options bo;
    bo.num_features = 5;
    seq->push_back(std::make_shared<BatchNorm1d>(bo));
    seq->push_back(std::make_shared<ReLU>());
    scale = register_parameter("scale", ones({1}));
  }
  Tensor forward(const Tensor& x) const {  // x: (B, N, 4)
    return mul(seq->forward(fc->forward(x).transpose(1, 2)), scale);
  }
  std::shared_ptr<Linear> fc;
  std::shared_ptr<Sequential> seq;
  Tensor scale;
};

std::vector<std::string> keys_of(const std::vector<std::pair<std::string, Tensor>>& v) {
  std::vector<std::string> k;
  for (auto& e : v) k.push_back(e.first);
  return k;
}

TEST(NnModule, NamedParametersAndBuffersUseDottedKeysInRegistrationOrder) {
  Generator gen(1);
  Toy t(gen);
  EXPECT_EQ(keys_of(t.named_parameters()),
            (std::vector<std::string>{"scale", "fc.weight", "fc.bias", "seq.0.weight", "seq.0.bias",
                                      "seq.1.weight", "seq.1.bias"}));
  EXPECT_EQ(keys_of(t.named_buffers()), (std::vector<std::string>{"seq.1.running_mean", "seq.1.running_var",
                                                                  "seq.1.num_batches_tracked"}));
  EXPECT_EQ(t.num_parameters(), 1 + 12 + 3 + 15 + 5 + 5 + 5);
  EXPECT_EQ(t.state_dict().size(), 10u);
  for (const auto& p : t.parameters()) EXPECT_TRUE(p.requires_grad() && p.is_leaf());
  EXPECT_EQ(t.submodule("seq.1").get(), t.seq->at<Module>(1).get());
  EXPECT_THROW(t.submodule("seq.7"), Error);
  EXPECT_EQ(t.named_modules().size(), 6u);  // "", fc, seq, seq.0, seq.1, seq.2
}

TEST(NnModule, RegistrationRejectsBadNames) {
  Module m;
  m.register_parameter("w", zeros({2}));
  EXPECT_THROW(m.register_parameter("w", zeros({2})), Error);
  EXPECT_THROW(m.register_buffer("w", zeros({2})), Error);
  EXPECT_THROW(m.register_parameter("a.b", zeros({2})), Error);
  EXPECT_THROW(m.register_parameter("", zeros({2})), Error);
  EXPECT_THROW(m.register_parameter("i", zeros({2}, DType::i64)), Error);
  EXPECT_THROW(m.register_module("c", std::shared_ptr<Module>()), Error);
}

TEST(NnModule, StateDictRoundTripThroughSafetensorsIsBitExact) {
  Generator g1(1), g2(2);
  Toy a(g1), b(g2);
  // Make the buffers non-trivial with one training step.
  a.forward(randn({2, 6, 4}, g1));
  const auto dir = test::fresh_temp_dir("roundtrip");
  a.save_weights(dir / "w.safetensors");
  LoadResult r = b.load_weights(dir / "w.safetensors");
  EXPECT_TRUE(r.missing_keys.empty() && r.unexpected_keys.empty());
  const TensorMap sa = a.state_dict(), sb = b.state_dict();
  ASSERT_EQ(sa.size(), sb.size());
  for (const auto& [k, v] : sa) {
    const Tensor& w = sb.at(k);
    ASSERT_EQ(v.shape(), w.shape()) << k;
    ASSERT_EQ(v.dtype(), w.dtype()) << k;
    const size_t bytes = static_cast<size_t>(v.numel()) * size_of(v.dtype());
    EXPECT_EQ(std::memcmp(v.contiguous().raw_data(), w.contiguous().raw_data(), bytes), 0) << k;
  }
  EXPECT_EQ(b.seq->at<BatchNorm1d>(1)->num_batches_tracked.item<int64_t>(), 1);
  // The handles kept by the layers see the loaded values (copy into, not replace).
  EXPECT_TRUE(test::all_close(b.fc->weight, a.fc->weight, 0, 0));
  std::filesystem::remove_all(dir);
}

TEST(NnModule, StrictLoadErrorNamesMissingUnexpectedAndMisshapedKeys) {
  Generator gen(3);
  Toy t(gen);
  TensorMap sd = t.state_dict();
  const Tensor before = t.fc->bias.clone();
  sd.erase("seq.0.bias");
  sd["extra.weight"] = zeros({1});
  sd["fc.weight"] = zeros({3, 5});
  sd["fc.bias"] = full({3}, 7.0);
  try {
    t.load_state_dict(sd, true, "my.safetensors");
    FAIL() << "no throw";
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("my.safetensors"), std::string::npos) << msg;
    EXPECT_NE(msg.find("missing keys (1): seq.0.bias"), std::string::npos) << msg;
    EXPECT_NE(msg.find("unexpected keys (1): extra.weight"), std::string::npos) << msg;
    EXPECT_NE(msg.find("fc.weight (expected (3, 4), got (3, 5))"), std::string::npos) << msg;
  }
  // All or nothing: fc.bias was valid but must not have been written.
  EXPECT_TRUE(test::all_close(t.fc->bias, before, 0, 0));
  // Non-strict: mis-shaped keys still throw; without them the lists come back.
  EXPECT_THROW(t.load_state_dict(sd, false), Error);
  sd.erase("fc.weight");
  LoadResult r = t.load_state_dict(sd, false);
  EXPECT_EQ(r.missing_keys, (std::vector<std::string>{"fc.weight", "seq.0.bias"}));
  EXPECT_EQ(r.unexpected_keys, std::vector<std::string>{"extra.weight"});
  EXPECT_TRUE(test::all_close(t.fc->bias, full({3}, 7.0), 0, 0));
}

TEST(NnModule, EvalSwitchesBatchNormToRunningStatistics) {
  Generator gen(4);
  BatchNorm2d::Options o;
  o.num_features = 3;
  BatchNorm2d bn(o);
  Tensor x = add(mul(randn({4, 3, 5, 5}, gen), 2.0), 3.0);
  EXPECT_TRUE(bn.is_training());
  Tensor y_train = bn.forward(x);
  // Training: batch statistics -> per-channel mean ~ 0; running stats moved 10% towards the batch's.
  EXPECT_LT(std::fabs(mean(y_train).item()), 1e-5);
  const auto rm = bn.running_mean.to_vector<double>();
  const auto bm = mean(x, {0, 2, 3}).to_vector<double>();
  for (int c = 0; c < 3; ++c) EXPECT_NEAR(rm[c], 0.1 * bm[c], 1e-5);
  EXPECT_EQ(bn.num_batches_tracked.item<int64_t>(), 1);
  bn.eval();
  EXPECT_FALSE(bn.is_training());
  const Tensor rm_before = bn.running_mean.clone();
  Tensor y_eval = bn.forward(x);
  // Eval: (x - running_mean) / sqrt(running_var + eps); stats untouched.
  Tensor ref =
      div(sub(x, bn.running_mean.view({1, 3, 1, 1})), sqrt(add(bn.running_var.view({1, 3, 1, 1}), 1e-5)));
  EXPECT_TRUE(test::all_close(y_eval, ref, 1e-5, 1e-5));
  EXPECT_FALSE(test::all_close(y_eval, y_train, 1e-3, 1e-3));
  EXPECT_TRUE(test::all_close(bn.running_mean, rm_before, 0, 0));
  EXPECT_EQ(bn.num_batches_tracked.item<int64_t>(), 1);
}

TEST(NnModule, TrainAndEvalRecurseIntoChildren) {
  Generator gen(5);
  Toy t(gen);
  t.eval();
  for (auto& [n, m] : t.named_modules()) EXPECT_FALSE(m->is_training()) << n;
  t.train();
  for (auto& [n, m] : t.named_modules()) EXPECT_TRUE(m->is_training()) << n;
}

TEST(NnModule, GradientsReachEveryParameterAndZeroGradClearsThem) {
  Generator gen(6);
  Toy t(gen);
  t.forward(randn({2, 7, 4}, gen));  // non-trivial running stats
  // Eval mode: in training the conv bias before BatchNorm would get an (exactly) zero gradient.
  t.eval();
  sum(square(t.forward(randn({2, 7, 4}, gen)))).backward();
  for (auto& [k, p] : t.named_parameters()) {
    ASSERT_TRUE(p.grad().defined()) << k;
    EXPECT_GT(sum(abs(p.grad())).item(), 0.0) << k;
  }
  t.zero_grad();
  for (auto& [k, p] : t.named_parameters()) EXPECT_FALSE(p.grad().defined()) << k;
}

TEST(NnLayers, LinearAndConvMatchNaiveLoops) {
  Generator gen(7);
  Linear lin(Linear::Options{3, 2}, gen);
  Tensor x = randn({4, 3}, gen);
  const auto y = lin.forward(x).to_vector<double>();
  const auto w = lin.weight.to_vector<double>(), b = lin.bias.to_vector<double>(), xv = x.to_vector<double>();
  for (int i = 0; i < 4; ++i)
    for (int o = 0; o < 2; ++o) {
      double s = b[o];
      for (int c = 0; c < 3; ++c) s += w[o * 3 + c] * xv[i * 3 + c];
      EXPECT_NEAR(y[i * 2 + o], s, 1e-5);
    }
  // A 1x1 Conv2d (GEMM path) equals the general conv2d op with the same weights.
  Conv2d c1(Conv2d::Options{3, 4, 1}, gen);
  Tensor img = randn({2, 3, 5, 6}, gen);
  EXPECT_TRUE(test::all_close(c1.forward(img), conv2d(img, c1.weight, c1.bias, 1, 0, 1), 1e-5, 1e-5));
  Conv2d c3(Conv2d::Options{3, 4, 3, 2, 1}, gen);
  EXPECT_EQ(c3.forward(img).shape(), (Shape{2, 4, 3, 3}));
  EXPECT_THROW(c3.forward(randn({2, 4, 5, 6}, gen)), Error);
  EXPECT_THROW(Conv1d(Conv1d::Options{3, 4, 3}, gen), Error);
}

TEST(NnLayers, DropoutIsIdentityInEvalAndDropsInTraining) {
  Generator gen(8);
  Dropout d(0.5, gen);
  Dropout2d d2(0.5, gen);
  Tensor x = ones({4, 8, 16});
  Tensor y = d.forward(x);
  const auto v = y.to_vector<double>();
  int zeros_n = 0;
  for (double e : v) {
    EXPECT_TRUE(e == 0.0 || e == 2.0);
    zeros_n += e == 0.0;
  }
  EXPECT_GT(zeros_n, 150);
  EXPECT_LT(zeros_n, 362);
  Tensor y2 = d2.forward(x);  // whole (b, c) rows equal
  for (int64_t i = 0; i < 32; ++i) {
    const auto row = y2.view({32, 16}).select(0, i).to_vector<double>();
    for (double e : row) EXPECT_EQ(e, row[0]);
  }
  d.eval();
  d2.eval();
  EXPECT_TRUE(d.forward(x).is_same(x) || test::all_close(d.forward(x), x, 0, 0));
  EXPECT_TRUE(test::all_close(d2.forward(x), x, 0, 0));
}

TEST(NnLayers, PReLUHasOneLearntSlopePerChannel) {
  PReLU p(2, 0.25);
  Tensor x = from_vector({-1.f, 2.f, -4.f, 3.f}, {1, 2, 2});
  EXPECT_TRUE(test::all_close(p.forward(x), from_vector({-0.25f, 2.f, -1.f, 3.f}, {1, 2, 2})));
  EXPECT_EQ(p.named_parameters()[0].first, "weight");
}

TEST(NnLayers, ActivationLayersAndSequentialAccess) {
  Tensor x = from_vector({-2.f, 0.5f}, {2});
  EXPECT_TRUE(test::all_close(LeakyReLU(0.2).forward(x), from_vector({-0.4f, 0.5f}, {2})));
  const double m = 0.5 * std::tanh(std::log1p(std::exp(0.5)));  // mish(0.5)
  EXPECT_NEAR(Mish().forward(x).to_vector<double>()[1], m, 1e-6);
  Sequential seq;
  seq.push_back(std::make_shared<ReLU>());
  seq.push_back(std::make_shared<LogSoftmax>(0));
  EXPECT_TRUE(test::all_close(seq.forward(x), log_softmax(relu(x), 0)));
  EXPECT_NE(seq.at<ReLU>(0), nullptr);
  EXPECT_THROW(seq.at<Mish>(0), Error);
  EXPECT_THROW(seq.at(2), Error);
}

TEST(NnInit, DistributionsFollowTorchFormulas) {
  Generator gen(9);
  const Shape s{64, 32, 3, 3};  // fan_in 288, fan_out 576
  EXPECT_EQ(init::fans(s).in, 288);
  EXPECT_EQ(init::fans(s).out, 576);
  auto stats = [](const Tensor& t) {
    const auto v = t.to_vector<double>();
    double m = 0, sq = 0, mx = 0;
    for (double e : v) {
      m += e;
      sq += e * e;
      mx = std::max(mx, std::fabs(e));
    }
    const double n = static_cast<double>(v.size());
    m /= n;
    return std::array<double, 3>{m, std::sqrt(sq / n - m * m), mx};
  };
  // Default Linear/Conv weight: U(+-1/sqrt(fan_in)) -> std = bound / sqrt(3).
  const double b = 1.0 / std::sqrt(288.0);
  auto d = stats(init::torch_default_weight(s, gen));
  EXPECT_LE(d[2], b);
  EXPECT_NEAR(d[1], b / std::sqrt(3.0), 0.03 * b);
  auto kn = stats(init::kaiming_normal(s, gen, 0.0, init::FanMode::fan_out, "relu"));
  EXPECT_NEAR(kn[1], std::sqrt(2.0 / 576), 0.03 * std::sqrt(2.0 / 576));
  auto ku = stats(init::kaiming_uniform(s, gen));
  EXPECT_LE(ku[2], std::sqrt(6.0 / 288));
  auto xu = stats(init::xavier_uniform(s, gen));
  EXPECT_LE(xu[2], std::sqrt(6.0 / (288 + 576)));
  auto xn = stats(init::xavier_normal(s, gen, 2.0));
  EXPECT_NEAR(xn[1], 2.0 * std::sqrt(2.0 / (288 + 576)), 0.03 * 2.0 * std::sqrt(2.0 / (288 + 576)));
  auto bias = stats(init::uniform_fan_in({1000}, 288, gen));
  EXPECT_LE(bias[2], b);
  EXPECT_NEAR(init::calculate_gain("leaky_relu", std::sqrt(5.0)), std::sqrt(1.0 / 3.0), 1e-12);
  EXPECT_THROW(init::calculate_gain("swish"), Error);
  EXPECT_THROW(init::fans({5}), Error);
  // Explicit generators: the same seed gives the same weights.
  Generator g1(42), g2(42);
  EXPECT_TRUE(test::all_close(init::kaiming_uniform(s, g1), init::kaiming_uniform(s, g2), 0, 0));
}

}  // namespace
}  // namespace kg::nn

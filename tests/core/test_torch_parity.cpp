// PyTorch parity: forward values and input gradients (for a fixed random upstream gradient) of conv2d,
// batch_norm (train incl. the updated running stats, eval), max/avg/adaptive pooling, bilinear (both
// alignments) and nearest upsampling, softmax/log_softmax, gather, matmul/linear, the pointwise conv1d and
// layer_norm against the fixtures that scripts/gen_fixtures.py wrote with torch 1.13
// (tests/fixtures/torch_ops.safetensors; torch is not needed here).
// Tolerances (float32 on both sides): rtol 1e-4, atol 1e-5; conv2d weight/bias gradients (sums over a few
// thousand products) atol 1e-4.
#include <gtest/gtest.h>

#include <functional>

#include "core/ops.h"
#include "core/serialize.h"
#include "test_util.h"

namespace kg {
namespace {

using test::all_close;

const TensorMap& fixtures() {
  static const TensorMap m = load_safetensors(std::string(KG_FIXTURE_DIR) + "/torch_ops.safetensors");
  return m;
}

const Tensor& get(const std::string& key) {
  auto it = fixtures().find(key);
  if (it == fixtures().end()) throw Error("torch_ops.safetensors: missing tensor " + key);
  return it->second;
}
bool has(const std::string& key) { return fixtures().count(key) != 0; }
Tensor leaf(const std::string& key) { return get(key).clone().set_requires_grad(); }
std::vector<int64_t> params(const std::string& name) { return get(name + ".params").to_vector<int64_t>(); }

/// Case names (the part before ".params") that start with prefix.
std::vector<std::string> cases(const std::string& prefix) {
  std::vector<std::string> out;
  for (const auto& [k, v] : fixtures()) {
    const std::string suffix = ".params";
    if (k.rfind(prefix, 0) == 0 && k.size() > suffix.size() &&
        k.compare(k.size() - suffix.size(), suffix.size(), suffix) == 0)
      out.push_back(k.substr(0, k.size() - suffix.size()));
  }
  return out;
}

struct Leaves {
  std::map<std::string, Tensor> t;  // "x", "w", "b" -> leaf
  Tensor operator[](const std::string& k) const { return t.count(k) ? t.at(k) : Tensor(); }
};

/// Loads the case's inputs that exist among `keys` as leaves, runs op, compares y and the input gradients.
void check_case(const std::string& name, const std::vector<std::string>& keys,
                const std::function<Tensor(const Leaves&)>& op, double rtol = 1e-4, double atol = 1e-5,
                double grad_param_atol = 1e-5) {
  SCOPED_TRACE(name);
  Leaves in;
  for (const std::string& k : keys)
    if (has(name + "." + k)) in.t[k] = leaf(name + "." + k);
  Tensor y = op(in);
  EXPECT_TRUE(all_close(y, get(name + ".y"), rtol, atol)) << "forward";
  y.backward(get(name + ".gy"));
  int grads = 0;
  for (const auto& [k, t] : in.t) {
    const std::string gk = name + ".g" + k;
    if (!has(gk)) continue;
    ++grads;
    ASSERT_TRUE(t.grad().defined()) << "no gradient for " << k;
    EXPECT_TRUE(all_close(t.grad(), get(gk), rtol, k == "x" ? atol : grad_param_atol)) << "gradient of " << k;
  }
  EXPECT_GE(grads, 1) << "the fixture has no gradients";
}

TEST(TorchParity, FixtureMetadata) {
  MetadataMap meta;
  load_safetensors(std::string(KG_FIXTURE_DIR) + "/torch_ops.safetensors", &meta);
  EXPECT_EQ(meta["generator"], "scripts/gen_fixtures.py");
  EXPECT_EQ(meta["seed"], "0");
}

TEST(TorchParity, Conv2d) {
  const auto names = cases("conv2d_");
  EXPECT_GE(names.size(), 5u);
  for (const std::string& n : names) {
    const auto p = params(n);  // stride_h, stride_w, pad_h, pad_w, dil_h, dil_w
    Conv2dOptions o;
    o.stride_h = p[0];
    o.stride_w = p[1];
    o.pad_h = p[2];
    o.pad_w = p[3];
    o.dil_h = p[4];
    o.dil_w = p[5];
    check_case(
        n, {"x", "w", "b"}, [&](const Leaves& l) { return conv2d(l["x"], l["w"], l["b"], o); }, 1e-4, 1e-5,
        1e-4);
  }
}

TEST(TorchParity, BatchNormTrainAndEval) {
  const auto names = cases("bn_");
  EXPECT_GE(names.size(), 4u);
  for (const std::string& n : names) {
    const bool training = params(n)[0] != 0;
    Tensor rm = get(n + ".rm0").clone(), rv = get(n + ".rv0").clone();
    check_case(n, {"x", "w", "b"}, [&](const Leaves& l) {
      return batch_norm(l["x"], l["w"], l["b"], rm, rv, training, 0.1, 1e-5);
    });
    EXPECT_TRUE(all_close(rm, get(n + ".rm"), 1e-5, 1e-6)) << n << " running_mean";
    EXPECT_TRUE(all_close(rv, get(n + ".rv"), 1e-5, 1e-6)) << n << " running_var";
  }
}

TEST(TorchParity, Pooling) {
  const auto maxp = cases("maxpool_"), avgp = cases("avgpool_"), adap = cases("adaptive_");
  EXPECT_GE(maxp.size(), 2u);
  EXPECT_GE(avgp.size(), 3u);
  EXPECT_GE(adap.size(), 5u);
  auto opts = [](const std::vector<int64_t>& p) {  // kh, kw, sh, sw, ph, pw, ceil, count_include_pad
    Pool2dOptions o;
    o.kernel_h = p[0];
    o.kernel_w = p[1];
    o.stride_h = p[2];
    o.stride_w = p[3];
    o.pad_h = p[4];
    o.pad_w = p[5];
    o.ceil_mode = p[6] != 0;
    o.count_include_pad = p[7] != 0;
    return o;
  };
  for (const std::string& n : maxp) {
    const Pool2dOptions o = opts(params(n));
    check_case(n, {"x"}, [&](const Leaves& l) { return max_pool2d(l["x"], o); });
  }
  for (const std::string& n : avgp) {
    const Pool2dOptions o = opts(params(n));
    check_case(n, {"x"}, [&](const Leaves& l) { return avg_pool2d(l["x"], o); });
  }
  for (const std::string& n : adap) {
    const auto p = params(n);
    check_case(n, {"x"}, [&](const Leaves& l) { return adaptive_avg_pool2d(l["x"], p[0], p[1]); });
  }
}

TEST(TorchParity, Resampling) {
  const auto bil = cases("bilinear_"), near = cases("nearest_");
  EXPECT_GE(bil.size(), 6u);
  EXPECT_GE(near.size(), 4u);
  for (const std::string& n : bil) {
    const auto p = params(n);  // out_h, out_w, align_corners
    check_case(n, {"x"}, [&](const Leaves& l) { return upsample_bilinear2d(l["x"], p[0], p[1], p[2] != 0); });
  }
  for (const std::string& n : near) {
    const auto p = params(n);  // out_h, out_w
    check_case(n, {"x"}, [&](const Leaves& l) { return upsample_nearest2d(l["x"], p[0], p[1]); });
  }
}

TEST(TorchParity, SoftmaxLogSoftmaxGather) {
  const auto sm = cases("softmax_"), lsm = cases("log_softmax_"), ga = cases("gather_");
  EXPECT_GE(sm.size(), 2u);
  EXPECT_GE(lsm.size(), 2u);
  EXPECT_GE(ga.size(), 2u);
  for (const std::string& n : sm) {
    const int64_t dim = params(n)[0];
    check_case(n, {"x"}, [&](const Leaves& l) { return softmax(l["x"], dim); });
  }
  for (const std::string& n : lsm) {
    const int64_t dim = params(n)[0];
    check_case(n, {"x"}, [&](const Leaves& l) { return log_softmax(l["x"], dim); });
  }
  for (const std::string& n : ga) {
    const int64_t dim = params(n)[0];
    const Tensor index = get(n + ".index");
    check_case(n, {"x"}, [&](const Leaves& l) { return gather(l["x"], dim, index); });
  }
}

TEST(TorchParity, MatmulLinearConv1dLayerNorm) {
  check_case("matmul_broadcast", {"a", "b"}, [](const Leaves& l) { return matmul(l["a"], l["b"]); });
  check_case("matmul_vector", {"a", "b"}, [](const Leaves& l) { return matmul(l["a"], l["b"]); });
  check_case("linear_3d", {"x", "w", "b"}, [](const Leaves& l) { return linear(l["x"], l["w"], l["b"]); });
  check_case("conv1d_1x1", {"x", "w", "b"},
             [](const Leaves& l) { return conv1d_1x1(l["x"], l["w"], l["b"]); });
  const auto ln = cases("layernorm_");
  EXPECT_GE(ln.size(), 2u);
  for (const std::string& n : ln) {
    const int64_t k = params(n)[0];
    check_case(n, {"x", "w", "b"},
               [&](const Leaves& l) { return layer_norm(l["x"], k, l["w"], l["b"], 1e-5); });
  }
}

}  // namespace
}  // namespace kg

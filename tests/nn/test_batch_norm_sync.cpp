// Synchronised BatchNorm without MPI: sync_batch_norm with an identity reducer equals batch_norm, its
// gradients pass gradcheck, two threads acting as two ranks reproduce the full-batch result, and the
// nn::BatchNorm hook switches between the two paths (and leaves the default bit-identical).
#include <gtest/gtest.h>

#include <condition_variable>
#include <mutex>
#include <thread>

#include "core/ops.h"
#include "nn/batch_norm.h"
#include "nn/sequential.h"
#include "test_util.h"

namespace kg {
namespace {

/// One process: the sum over "all processes" is the value itself. Counts calls and elements.
class IdentityReducer final : public StatReducer {
 public:
  void sum(double*, int64_t n) override {
    ++calls;
    elements += n;
  }
  int calls = 0;
  int64_t elements = 0;
};

/// P threads acting as P ranks: sum() blocks until all P have called it, then returns the elementwise sum.
class RendezvousReducer final : public StatReducer {
 public:
  explicit RendezvousReducer(int parties) : parties_(parties) {}
  void sum(double* data, int64_t n) override {
    std::unique_lock<std::mutex> lock(mu_);
    const int64_t round = round_;
    if (arrived_ == 0)
      acc_.assign(data, data + n);
    else
      for (int64_t i = 0; i < n; ++i) acc_[static_cast<size_t>(i)] += data[i];
    if (++arrived_ == parties_) {
      result_ = acc_;
      arrived_ = 0;
      ++round_;
      cv_.notify_all();
    } else {
      cv_.wait(lock, [&] { return round_ != round; });
    }
    std::copy(result_.begin(), result_.begin() + n, data);
  }

 private:
  int parties_;
  std::mutex mu_;
  std::condition_variable cv_;
  int arrived_ = 0;
  int64_t round_ = 0;
  std::vector<double> acc_, result_;
};

struct BnCase {
  Tensor x, w, b, rm, rv, gy;
};

BnCase make_case(const Shape& shape, DType dt, uint64_t seed, double mean = 0.5) {
  Generator g(seed);
  const int64_t C = shape[1];
  BnCase c;
  c.x = randn(shape, g, mean, 2.0, dt);
  c.w = rand({C}, g, 0.5, 1.5, dt);
  c.b = randn({C}, g, 0.0, 1.0, dt);
  c.rm = randn({C}, g, 0.0, 0.1, dt);
  c.rv = rand({C}, g, 0.5, 1.5, dt);
  c.gy = randn(shape, g, 0.0, 1.0, dt);
  return c;
}

/// y, dx, dw, db of one forward/backward with f; running stats updated in place on clones.
struct BnResult {
  Tensor y, gx, gw, gb, rm, rv;
};

template <class F>
BnResult run_bn(const BnCase& c, F&& f) {
  BnResult r;
  Tensor x = c.x.clone().set_requires_grad(), w = c.w.clone().set_requires_grad(),
         b = c.b.clone().set_requires_grad();
  r.rm = c.rm.clone();
  r.rv = c.rv.clone();
  r.y = f(x, w, b, r.rm, r.rv);
  sum(mul(r.y, c.gy)).backward();
  r.gx = x.grad();
  r.gw = w.grad();
  r.gb = b.grad();
  return r;
}

TEST(SyncBatchNorm, IdentityReducerMatchesBatchNormF32) {
  for (const Shape& shape : std::vector<Shape>{{4, 3}, {3, 5, 7}, {2, 4, 600}, {2, 3, 4, 5}}) {
    const BnCase c = make_case(shape, DType::f32, 7, 3.0);
    auto red = std::make_shared<IdentityReducer>();
    const BnResult ref = run_bn(c, [](auto& x, auto& w, auto& b, auto& rm, auto& rv) {
      return batch_norm(x, w, b, rm, rv, true, 0.1, 1e-5);
    });
    const BnResult got = run_bn(c, [&](auto& x, auto& w, auto& b, auto& rm, auto& rv) {
      return sync_batch_norm(x, w, b, rm, rv, 0.1, 1e-5, red);
    });
    SCOPED_TRACE(shape_str(shape));
    EXPECT_TRUE(test::all_close(got.y, ref.y, 1e-5, 1e-5));
    EXPECT_TRUE(test::all_close(got.gx, ref.gx, 1e-4, 1e-5));
    EXPECT_TRUE(test::all_close(got.gw, ref.gw, 1e-4, 1e-4));
    EXPECT_TRUE(test::all_close(got.gb, ref.gb, 1e-5, 1e-5));
    EXPECT_TRUE(test::all_close(got.rm, ref.rm, 1e-6, 1e-6));
    EXPECT_TRUE(test::all_close(got.rv, ref.rv, 1e-6, 1e-6));
    // Forward: count+sum, then squares; backward: one reduction of 2C.
    EXPECT_EQ(red->calls, 3);
    EXPECT_EQ(red->elements, (shape[1] + 1) + shape[1] + 2 * shape[1]);
  }
}

TEST(SyncBatchNorm, IdentityReducerMatchesBatchNormF64Tightly) {
  const BnCase c = make_case({3, 4, 9}, DType::f64, 11, 100.0);
  auto red = std::make_shared<IdentityReducer>();
  const BnResult ref = run_bn(c, [](auto& x, auto& w, auto& b, auto& rm, auto& rv) {
    return batch_norm(x, w, b, rm, rv, true, 0.3, 1e-5);
  });
  const BnResult got = run_bn(c, [&](auto& x, auto& w, auto& b, auto& rm, auto& rv) {
    return sync_batch_norm(x, w, b, rm, rv, 0.3, 1e-5, red);
  });
  EXPECT_TRUE(test::all_close(got.y, ref.y, 1e-11, 1e-11));
  EXPECT_TRUE(test::all_close(got.gx, ref.gx, 1e-10, 1e-11));
  EXPECT_TRUE(test::all_close(got.gw, ref.gw, 1e-10, 1e-11));
  EXPECT_TRUE(test::all_close(got.rv, ref.rv, 1e-12, 1e-12));
}

TEST(SyncBatchNorm, Gradcheck) {
  Generator g(3);
  auto red = std::make_shared<IdentityReducer>();
  Tensor x = randn({3, 4, 5}, g, 0.0, 1.0, DType::f64).set_requires_grad();
  Tensor w = rand({4}, g, 0.5, 1.5, DType::f64).set_requires_grad();
  Tensor b = randn({4}, g, 0.0, 1.0, DType::f64).set_requires_grad();
  // A transposed view of x (non-contiguous input), no running stats.
  EXPECT_TRUE(test::gradcheck_ok(
      [&](const std::vector<Tensor>& in) {
        return sync_batch_norm(in[0].transpose(1, 2).transpose(1, 2), in[1], in[2], Tensor(), Tensor(), 0.1,
                               1e-5, red);
      },
      {x, w, b}));
}

TEST(SyncBatchNorm, TwoThreadRanksEqualFullBatch) {
  // Global batch 5 split 3 + 2: the per-rank outputs are the full batch's rows, the input gradients too, and
  // the weight/bias gradients of the ranks sum to the full batch's.
  const BnCase c = make_case({5, 6, 40}, DType::f32, 21, 1.0);
  const BnResult ref = run_bn(c, [](auto& x, auto& w, auto& b, auto& rm, auto& rv) {
    return batch_norm(x, w, b, rm, rv, true, 0.1, 1e-5);
  });
  auto red = std::make_shared<RendezvousReducer>(2);
  BnResult part[2];
  const int64_t lo[2] = {0, 3}, len[2] = {3, 2};
  std::vector<std::thread> threads;
  for (int r = 0; r < 2; ++r) {
    threads.emplace_back([&, r] {
      BnCase mine = c;
      mine.x = c.x.narrow(0, lo[r], len[r]).contiguous();
      mine.gy = c.gy.narrow(0, lo[r], len[r]).contiguous();
      part[r] = run_bn(mine, [&](auto& x, auto& w, auto& b, auto& rm, auto& rv) {
        return sync_batch_norm(x, w, b, rm, rv, 0.1, 1e-5, red);
      });
    });
  }
  for (auto& t : threads) t.join();
  for (int r = 0; r < 2; ++r) {
    SCOPED_TRACE(r);
    EXPECT_TRUE(test::all_close(part[r].y, ref.y.narrow(0, lo[r], len[r]), 1e-5, 1e-5));
    EXPECT_TRUE(test::all_close(part[r].gx, ref.gx.narrow(0, lo[r], len[r]), 1e-4, 1e-5));
    EXPECT_TRUE(test::all_close(part[r].rm, ref.rm, 1e-6, 1e-6));
    EXPECT_TRUE(test::all_close(part[r].rv, ref.rv, 1e-6, 1e-6));
  }
  EXPECT_TRUE(test::all_close(add(part[0].gw, part[1].gw), ref.gw, 1e-4, 1e-4));
  EXPECT_TRUE(test::all_close(add(part[0].gb, part[1].gb), ref.gb, 1e-5, 1e-5));
  // The same halves with plain (local) batch_norm do not reproduce the full batch: the check can fail.
  const Tensor local = batch_norm(c.x.narrow(0, 0, 3), c.w, c.b, Tensor(), Tensor(), true);
  EXPECT_FALSE(test::all_close(local, ref.y.narrow(0, 0, 3), 1e-3, 1e-3));
}

TEST(SyncBatchNorm, RankWithEmptyBatchStillTakesPart) {
  const BnCase c = make_case({2, 3, 8}, DType::f64, 5);
  const BnResult ref = run_bn(c, [](auto& x, auto& w, auto& b, auto& rm, auto& rv) {
    return batch_norm(x, w, b, rm, rv, true, 0.1, 1e-5);
  });
  auto red = std::make_shared<RendezvousReducer>(2);
  BnResult part[2];
  std::vector<std::thread> threads;
  for (int r = 0; r < 2; ++r) {
    threads.emplace_back([&, r] {
      BnCase mine = c;
      mine.x = c.x.narrow(0, 0, r == 0 ? 2 : 0).contiguous();
      mine.gy = c.gy.narrow(0, 0, r == 0 ? 2 : 0).contiguous();
      part[r] = run_bn(mine, [&](auto& x, auto& w, auto& b, auto& rm, auto& rv) {
        return sync_batch_norm(x, w, b, rm, rv, 0.1, 1e-5, red);
      });
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_TRUE(test::all_close(part[0].y, ref.y, 1e-12, 1e-12));
  EXPECT_TRUE(test::all_close(part[0].gx, ref.gx, 1e-10, 1e-12));
  EXPECT_EQ(part[1].y.numel(), 0);
  EXPECT_TRUE(test::all_close(part[1].rm, ref.rm, 1e-12, 1e-12));
}

TEST(SyncBatchNorm, Errors) {
  auto red = std::make_shared<IdentityReducer>();
  auto msg = [&](const Tensor& x, const Tensor& w, std::shared_ptr<StatReducer> r) {
    return test::error_message([&] { sync_batch_norm(x, w, Tensor(), Tensor(), Tensor(), 0.1, 1e-5, r); });
  };
  EXPECT_NE(msg(ones({2, 3}), Tensor(), nullptr).find("no StatReducer"), std::string::npos);
  EXPECT_NE(msg(ones({1, 3}), Tensor(), red).find("more than 1 value per channel"), std::string::npos);
  EXPECT_NE(msg(ones({2, 3}), ones({4}), red).find("weight must be (3)"), std::string::npos);
  EXPECT_NE(msg(ones({3}), Tensor(), red).find("expected x (B, C, ...)"), std::string::npos);
}

TEST(BatchNormHook, DefaultIsPlainBatchNormBitForBit) {
  nn::BatchNorm1d bn({.num_features = 4});
  ASSERT_EQ(bn.hooks().reducer, nullptr);
  Generator g(9);
  const Tensor x = randn({3, 4, 10}, g);
  const Tensor rm = zeros({4}), rv = ones({4});
  const Tensor ref = batch_norm(x, ones({4}), zeros({4}), rm, rv, true, 0.1, 1e-5);
  const Tensor y = bn.forward(x);
  EXPECT_EQ(y.to_vector<float>(), ref.to_vector<float>());
  EXPECT_EQ(bn.running_mean.to_vector<float>(), rm.to_vector<float>());
  EXPECT_EQ(bn.running_var.to_vector<float>(), rv.to_vector<float>());
}

// The reducer is set layer by layer by a walk over the network (no process-wide state): every batch norm
// under the root, nested or not, and the scope puts each layer's previous reducer back.
TEST(BatchNormHook, ReducerUsedOnlyInTrainingAndScopeRestores) {
  auto red = std::make_shared<IdentityReducer>();
  nn::Sequential net;
  auto bn = net.push_back(std::make_shared<nn::BatchNorm1d>(nn::BatchNormBase::Options{.num_features = 3}));
  auto inner = net.push_back(std::make_shared<nn::Sequential>());
  auto bn2 =
      inner->push_back(std::make_shared<nn::BatchNorm1d>(nn::BatchNormBase::Options{.num_features = 3}));
  nn::BatchNorm1d outside({.num_features = 3});
  Generator g(2);
  const Tensor x = randn({4, 3, 6}, g).set_requires_grad();
  {
    nn::BatchNormStatReducerScope scope(net, red);
    EXPECT_EQ(bn->hooks().reducer, red);
    EXPECT_EQ(bn2->hooks().reducer, red);
    EXPECT_EQ(outside.hooks().reducer, nullptr);
    Tensor y = bn->forward(x);
    EXPECT_EQ(red->calls, 2);
    sum(mul(y, y)).backward();
    EXPECT_EQ(red->calls, 3);
    EXPECT_EQ(bn->num_batches_tracked.item<int64_t>(), 1);
    bn->eval();
    bn->forward(x);
    EXPECT_EQ(red->calls, 3);  // eval never synchronises
    bn->train();
    outside.forward(x);
    EXPECT_EQ(red->calls, 3);  // a layer outside the walked network keeps its own statistics
    // The functional form for blocks that call the op directly.
    bn->hooks().batch_norm(x, bn->weight, bn->bias, Tensor(), Tensor(), true);
    EXPECT_EQ(red->calls, 5);
    bn->hooks().batch_norm(x, bn->weight, bn->bias, bn->running_mean, bn->running_var, false);
    EXPECT_EQ(red->calls, 5);
  }
  EXPECT_EQ(bn->hooks().reducer, nullptr);
  EXPECT_EQ(bn2->hooks().reducer, nullptr);
  bn->forward(x);
  EXPECT_EQ(red->calls, 5);
  EXPECT_EQ(nn::set_batch_norm_stat_reducer(net, red), 2);
  EXPECT_EQ(bn2->hooks().reducer, red);
}

// The momentum override (precise-BN recalibration) replaces each layer's momentum while set.
TEST(BatchNormHook, MomentumOverrideReplacesEachLayersMomentum) {
  Generator g(4);
  const Tensor x = randn({4, 2, 9}, g, 1.0, 3.0);
  std::vector<double> m(2, 0.0);
  const std::vector<float> xv = x.to_vector<float>();
  for (int b = 0; b < 4; ++b)
    for (int c = 0; c < 2; ++c)
      for (int i = 0; i < 9; ++i)
        m[static_cast<size_t>(c)] += xv[static_cast<size_t>((b * 2 + c) * 9 + i)] / 36.0;
  nn::Sequential net;
  auto bn = net.push_back(std::make_shared<nn::BatchNorm1d>(nn::BatchNormBase::Options{.num_features = 2}));
  EXPECT_EQ(nn::set_batch_norm_momentum_override(net, 1.0), 1);
  bn->forward(x);  // momentum 1: the batch mean exactly
  for (int c = 0; c < 2; ++c) EXPECT_NEAR(bn->running_mean.to_vector<double>()[c], m[c], 1e-5);
  nn::set_batch_norm_momentum_override(net, 0.5);
  bn->forward(mul(x, 2.0));  // mean 2m: 0.5 m + 0.5 * 2m
  for (int c = 0; c < 2; ++c) EXPECT_NEAR(bn->running_mean.to_vector<double>()[c], 1.5 * m[c], 1e-5);
  nn::set_batch_norm_momentum_override(net, -1.0);  // back to the layer's own 0.1
  bn->forward(x);
  for (int c = 0; c < 2; ++c)
    EXPECT_NEAR(bn->running_mean.to_vector<double>()[c], 0.9 * 1.5 * m[c] + 0.1 * m[c], 1e-5);
}

}  // namespace
}  // namespace kg

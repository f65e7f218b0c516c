// Single-process tests of the distributed building blocks: the sharded sampler's properties, a group of one
// (the local fallback, or MPI's singleton mode when built with MPI), and gradient bucket assignment. The
// multi-rank behaviour is tested under mpirun in tests/mpi/.
#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <set>

#include "core/ops.h"
#include "nn/batch_norm.h"
#include "nn/conv.h"
#include "nn/sequential.h"
#include "test_util.h"
#include "train/distributed.h"
#include "train/distributed_grad.h"
#include "train/distributed_sampler.h"

namespace kg::train {
namespace {

/// One group for the whole program: MPI can be initialised only once per process.
Distributed& group() {
  static Distributed dist;
  return dist;
}

TEST(DistributedSampler, ShardsAreDisjointCoverAndHaveEqualLength) {
  for (int64_t n : {1, 7, 10, 13, 64}) {
    for (int W : {1, 2, 3, 4}) {
      for (int64_t B : {1, 2, 3}) {
        SCOPED_TRACE(str("n ", n, " W ", W, " B ", B));
        const ShardOptions opt{.shuffle = true, .batch_size = B};
        const std::vector<int64_t> order = global_order(n, 3, 42, W, opt);
        const int64_t len = shard_size(n, W, B);
        ASSERT_EQ(static_cast<int64_t>(order.size()), len * W);
        EXPECT_EQ(len % B, 0);
        EXPECT_GE(len * W, n);
        EXPECT_LT(len * W - n, W * B);  // padding is less than one global batch
        std::multiset<int64_t> seen;
        for (int r = 0; r < W; ++r) {
          const std::vector<int64_t> mine = shard_indices(n, 3, 42, r, W, opt);
          ASSERT_EQ(static_cast<int64_t>(mine.size()), len);
          // Rank r holds exactly the positions r, r + W, ... of the shared global order.
          for (size_t i = 0; i < mine.size(); ++i) EXPECT_EQ(mine[i], order[i * static_cast<size_t>(W) + r]);
          seen.insert(mine.begin(), mine.end());
        }
        // Every index appears, the padding repeats each index at most ceil(total / n) times.
        for (int64_t i = 0; i < n; ++i) {
          EXPECT_GE(seen.count(i), 1u);
          EXPECT_LE(static_cast<int64_t>(seen.count(i)), (len * W + n - 1) / n);
        }
        EXPECT_EQ(static_cast<int64_t>(seen.size()), len * W);
      }
    }
  }
}

TEST(DistributedSampler, FirstPassIsAPermutationSharedByAllWorldSizes) {
  const std::vector<int64_t> one = global_order(20, 5, 7, 1);
  const std::vector<int64_t> three = global_order(20, 5, 7, 3);
  ASSERT_EQ(one.size(), 20u);
  ASSERT_EQ(three.size(), 21u);
  EXPECT_TRUE(std::equal(one.begin(), one.end(), three.begin()));
  EXPECT_EQ(three[20], three[0]);  // padding wraps around
  std::vector<int64_t> sorted = one;
  std::sort(sorted.begin(), sorted.end());
  for (int64_t i = 0; i < 20; ++i) EXPECT_EQ(sorted[static_cast<size_t>(i)], i);
}

TEST(DistributedSampler, ReshufflesPerEpochAndRepeatsPerSeed) {
  const auto e0 = shard_indices(100, 0, 1, 1, 2), e0b = shard_indices(100, 0, 1, 1, 2);
  const auto e1 = shard_indices(100, 1, 1, 1, 2), s2 = shard_indices(100, 0, 2, 1, 2);
  EXPECT_EQ(e0, e0b);
  EXPECT_NE(e0, e1);
  EXPECT_NE(e0, s2);
  const auto plain = shard_indices(10, 4, 1, 1, 2, {.shuffle = false});
  EXPECT_EQ(plain, (std::vector<int64_t>{1, 3, 5, 7, 9}));
}

TEST(DistributedSampler, GlobalStepMatchesSingleProcessBigBatch) {
  // Step k of a 3-rank run with batch 2 per rank sees the samples of step k of one process with batch 6.
  const int W = 3;
  const int64_t B = 2, n = 25;
  const auto single = shard_indices(n, 2, 9, 0, 1, {.batch_size = W * B});
  std::vector<std::vector<int64_t>> ranks;
  for (int r = 0; r < W; ++r) ranks.push_back(shard_indices(n, 2, 9, r, W, {.batch_size = B}));
  ASSERT_EQ(single.size(), ranks[0].size() * W);
  for (size_t k = 0; k < ranks[0].size() / B; ++k) {
    std::multiset<int64_t> step(single.begin() + static_cast<int64_t>(k) * W * B,
                                single.begin() + static_cast<int64_t>(k + 1) * W * B);
    std::multiset<int64_t> dist;
    for (const auto& m : ranks)
      dist.insert(m.begin() + static_cast<int64_t>(k) * B, m.begin() + static_cast<int64_t>(k + 1) * B);
    EXPECT_EQ(step, dist) << "step " << k;
  }
}

TEST(DistributedSampler, RejectsBadArguments) {
  EXPECT_NE(test::error_message([] { shard_indices(0, 0, 1, 0, 1); }).find("dataset_size"),
            std::string::npos);
  EXPECT_NE(test::error_message([] { shard_indices(5, 0, 1, 2, 2); }).find("rank 2 outside"),
            std::string::npos);
  EXPECT_NE(test::error_message([] { shard_indices(5, -1, 1, 0, 1); }).find("epoch"), std::string::npos);
  EXPECT_NE(test::error_message([] { shard_indices(5, 0, 1, 0, 1, {.batch_size = 0}); }).find("batch_size"),
            std::string::npos);
}

TEST(DistributedSingle, GroupOfOne) {
  Distributed& d = group();
  EXPECT_EQ(d.rank(), 0);
  EXPECT_EQ(d.world_size(), 1);
  EXPECT_TRUE(d.is_main());
#ifdef KG_HAVE_MPI
  EXPECT_TRUE(Distributed::compiled_with_mpi());
  EXPECT_NE(d.description().find("mpi"), std::string::npos) << d.description();
#else
  EXPECT_FALSE(Distributed::compiled_with_mpi());
  EXPECT_NE(d.description().find("local"), std::string::npos) << d.description();
#endif
  d.barrier();
}

TEST(DistributedSingle, CollectivesAreIdentity) {
  Distributed& d = group();
  EXPECT_EQ(d.all_reduce_sum(2.5), 2.5);
  EXPECT_EQ(d.all_reduce_sum(int64_t{7}), 7);
  EXPECT_EQ(d.all_reduce_mean(3.0), 3.0);
  EXPECT_EQ(d.all_reduce_sum(std::vector<double>{1, 2, 3}), (std::vector<double>{1, 2, 3}));
  EXPECT_TRUE(d.any(true));
  EXPECT_FALSE(d.any(false));
  std::vector<float> v{1, 2, 3};
  const Distributed::Handle h = d.start_all_reduce_sum(v.data(), 3);
  d.wait(h);
  EXPECT_EQ(v, (std::vector<float>{1, 2, 3}));
  EXPECT_NE(test::error_message([&] { d.wait(h); }).find("unknown or already completed"), std::string::npos);
  EXPECT_NE(test::error_message([&] { d.broadcast_bytes(v.data(), 4, 1); }).find("root 1 outside"),
            std::string::npos);
}

TEST(DistributedSingle, BroadcastKeepsValues) {
  Distributed& d = group();
  Generator g(1);
  nn::Sequential m;
  m.push_back(std::make_shared<nn::Conv1d>(nn::Conv1d::Options{.in = 3, .out = 4}, g));
  m.push_back(std::make_shared<nn::BatchNorm1d>(nn::BatchNorm1d::Options{.num_features = 4}));
  const TensorMap before = m.state_dict();
  std::map<std::string, std::vector<double>> copy;
  for (const auto& [k, t] : before) copy[k] = t.to_vector<double>();
  d.broadcast_module(m);
  for (const auto& [k, t] : m.state_dict()) EXPECT_EQ(t.to_vector<double>(), copy[k]) << k;
  EXPECT_NE(test::error_message([&] { d.broadcast({Tensor()}); }).find("undefined"), std::string::npos);
}

TEST(DistributedSingle, SyncBatchNormScopeIsInactiveForOneProcess) {
  Distributed& d = group();
  {
    nn::BatchNorm1d bn({.num_features = 2});
    SyncBatchNormScope scope(d, bn, true);
    EXPECT_FALSE(scope.active());
    EXPECT_EQ(bn.hooks().reducer, nullptr);
  }
  // The reducer itself works on a group of one (identity), e.g. for a 1-rank run that forces it.
  std::vector<double> v{1.5, -2};
  d.stat_reducer()->sum(v.data(), 2);
  EXPECT_EQ(v, (std::vector<double>{1.5, -2}));
}

std::vector<NamedParameter> toy_params() {
  return {{"a.weight", zeros({10, 10})},         // 400 bytes
          {"a.bias", zeros({10})},               // 40
          {"b.weight", zeros({5}, DType::f64)},  // 40, the other dtype
          {"c.weight", zeros({30, 10})},         // 1200: larger than a bucket
          {"c.bias", zeros({10})}};
}

TEST(GradientReducer, BucketsGoInReverseOrderByDtypeAndSize) {
  std::vector<NamedParameter> params = toy_params();
  for (auto& [n, p] : params) p.set_requires_grad();
  GradientReducer red(group(), params, 480);
  // Reverse order: c.bias + (c.weight does not fit) -> [c.bias], [c.weight], then b.weight (f64 bucket),
  // then a.bias and a.weight (440 bytes) in the f32 bucket opened after c.weight.
  ASSERT_EQ(red.num_buckets(), 4);
  EXPECT_EQ(red.bucket_names(0), (std::vector<std::string>{"c.bias"}));
  EXPECT_EQ(red.bucket_names(1), (std::vector<std::string>{"c.weight"}));
  EXPECT_EQ(red.bucket_names(2), (std::vector<std::string>{"b.weight"}));
  EXPECT_EQ(red.bucket_names(3), (std::vector<std::string>{"a.bias", "a.weight"}));
  EXPECT_EQ(red.bucket_of(0), 3);
  EXPECT_EQ(red.bucket_of(2), 2);
  EXPECT_EQ(red.buffer_bytes(), (10 + 1 + 300 + 1 + 110 + 2) * 4 + (5 + 1) * 8);
  GradientReducer one(group(), params);  // default 25 MiB: one bucket per dtype
  EXPECT_EQ(one.num_buckets(), 2);
}

TEST(GradientReducer, SingleProcessLeavesGradientsAlone) {
  std::vector<NamedParameter> params = toy_params();
  for (auto& [n, p] : params) p.set_requires_grad();
  params[0].second.set_grad(full({10, 10}, 2.0));
  const Tensor g0 = params[0].second.grad();
  GradientReducer red(group(), params, 64);
  red.all_reduce_mean();
  EXPECT_TRUE(params[0].second.grad().is_same(g0));
  EXPECT_EQ(params[0].second.grad().to_vector<float>()[5], 2.0f);
  EXPECT_FALSE(params[1].second.grad().defined());
  // The fine-grained interface: marking every parameter starts every bucket; double marks are errors.
  for (size_t i = 0; i < params.size(); ++i) red.mark_ready(i);
  EXPECT_NE(test::error_message([&] { red.mark_ready(0); }).find("already marked"), std::string::npos);
  EXPECT_NE(test::error_message([&] { red.start_bucket(0); }).find("already started"), std::string::npos);
  red.finish();
  red.mark_ready(0);  // a new step after finish()
  red.finish();
  EXPECT_EQ(params[0].second.grad().to_vector<float>()[0], 2.0f);
}

TEST(GradientReducer, RejectsBadParameters) {
  EXPECT_NE(test::error_message([] {
              GradientReducer(group(), {{"x", Tensor()}});
            }).find("'x' is undefined"),
            std::string::npos);
  EXPECT_NE(test::error_message([] {
              GradientReducer(group(), {{"i", zeros({2}, DType::i64)}});
            }).find("expected f32"),
            std::string::npos);
  EXPECT_NE(test::error_message([] { GradientReducer(group(), toy_params(), 0); }).find("bucket_bytes"),
            std::string::npos);
}

}  // namespace
}  // namespace kg::train

// Under mpirun (2 or 3 ranks): scalar reductions, broadcast of a module from rank 0 (ranks seeded
// differently end up identical), bucketed gradient all-reduce equals the mean, and the sharded sampler
// splits one permutation across the real ranks.
#include <gtest/gtest.h>

#include <cmath>

#include "core/ops.h"
#include "mpi_test_group.h"
#include "nn/batch_norm.h"
#include "nn/conv.h"
#include "nn/sequential.h"
#include "test_util.h"
#include "train/distributed_grad.h"
#include "train/distributed_sampler.h"

namespace kg::train {
namespace {

using test::mpi_group;

TEST(MpiCollectives, ScalarsAndBuffers) {
  const Distributed& d = mpi_group();
  const int W = d.world_size(), r = d.rank();
  EXPECT_GE(W, 2) << "run under mpirun -np 2 or more";
  EXPECT_TRUE(Distributed::compiled_with_mpi());
  EXPECT_EQ(d.is_main(), r == 0);
  EXPECT_EQ(d.all_reduce_sum(static_cast<double>(r + 1)), W * (W + 1) / 2.0);
  EXPECT_EQ(d.all_reduce_sum(static_cast<int64_t>(r) * (int64_t{1} << 40)),
            static_cast<int64_t>(W * (W - 1) / 2) * (int64_t{1} << 40));
  EXPECT_DOUBLE_EQ(d.all_reduce_mean(static_cast<double>(r)), (W - 1) / 2.0);
  EXPECT_TRUE(d.any(r == W - 1));
  EXPECT_FALSE(d.any(false));
  std::vector<double> mx{static_cast<double>(r), -static_cast<double>(r)};
  d.all_reduce_max(mx.data(), 2);
  EXPECT_EQ(mx, (std::vector<double>{W - 1.0, 0.0}));
  std::vector<double> mn{static_cast<double>(r)};
  d.all_reduce_min(mn.data(), 1);
  EXPECT_EQ(mn[0], 0.0);
  // Non-blocking sums of two buffers in flight at once, waited in the opposite order.
  std::vector<float> a(1000, static_cast<float>(r)), b(7, 1.0f);
  const Distributed::Handle ha = d.start_all_reduce_sum(a.data(), 1000);
  const Distributed::Handle hb = d.start_all_reduce_sum(b.data(), 7);
  d.wait(hb);
  d.wait(ha);
  EXPECT_EQ(a[999], static_cast<float>(W * (W - 1) / 2));
  EXPECT_EQ(b[0], static_cast<float>(W));
  double empty = 5;
  d.all_reduce_sum(&empty, 0);  // a zero count is allowed and touches nothing
  EXPECT_EQ(empty, 5);
  d.barrier();
}

std::shared_ptr<nn::Sequential> small_net(uint64_t seed) {
  Generator g(seed);
  auto m = std::make_shared<nn::Sequential>();
  m->push_back(std::make_shared<nn::Conv1d>(nn::Conv1d::Options{.in = 3, .out = 5}, g));
  m->push_back(std::make_shared<nn::BatchNorm1d>(nn::BatchNorm1d::Options{.num_features = 5}));
  m->push_back(std::make_shared<nn::Conv1d>(nn::Conv1d::Options{.in = 5, .out = 2}, g));
  return m;
}

/// max over ranks of max |a - b| (so every rank sees the same verdict).
double group_max_diff(const Distributed& d, const Tensor& a, const Tensor& b) {
  const auto x = a.to_vector<double>(), y = b.to_vector<double>();
  double m = 0;
  for (size_t i = 0; i < x.size(); ++i) m = std::max(m, std::fabs(x[i] - y[i]));
  d.all_reduce_max(&m, 1);
  return m;
}

TEST(MpiBroadcast, DifferentlySeededRanksBecomeIdentical) {
  const Distributed& d = mpi_group();
  auto net = small_net(100 + static_cast<uint64_t>(d.rank()));  // a different init on every rank
  auto bn = net->at<nn::BatchNorm1d>(1);
  fill_(bn->running_mean, 0.5 * d.rank());
  bn->num_batches_tracked.data<int64_t>()[0] = 10 + d.rank();
  const auto ref = small_net(100);  // what rank 0 holds; every rank can rebuild it
  fill_(ref->at<nn::BatchNorm1d>(1)->running_mean, 0.0);
  ref->at<nn::BatchNorm1d>(1)->num_batches_tracked.data<int64_t>()[0] = 10;
  const TensorMap want = ref->state_dict();
  double before = 0;
  for (const auto& [k, t] : net->state_dict()) before = std::max(before, group_max_diff(d, t, want.at(k)));
  EXPECT_GT(before, 1e-3);  // the ranks really differed
  d.broadcast_module(*net);
  for (const auto& [k, t] : net->state_dict()) {
    EXPECT_EQ(t.to_vector<double>(), want.at(k).to_vector<double>()) << k << " on rank " << d.rank();
  }
}

TEST(MpiBroadcast, NonContiguousAndMismatchedLists) {
  const Distributed& d = mpi_group();
  Tensor base = full({4, 3}, static_cast<double>(d.rank() + 1));
  Tensor view = base.transpose(0, 1);  // non-contiguous
  Tensor ints = full({5}, static_cast<double>(d.rank()), DType::i64);
  d.broadcast({view, ints});
  EXPECT_EQ(base.to_vector<float>(), std::vector<float>(12, 1.0f));
  EXPECT_EQ(ints.to_vector<int64_t>(), std::vector<int64_t>(5, 0));
  // A rank with another shape: every rank throws (nothing is written), and the group still works after.
  Tensor t = zeros({d.rank() == 1 ? 3 : 2});
  const std::string msg = test::error_message([&] { d.broadcast({ones({1}), t}); });
  EXPECT_NE(msg.find("first mismatch at index 1"), std::string::npos) << msg;
  EXPECT_EQ(t.to_vector<float>()[0], 0.0f);
  const std::string msg2 = test::error_message([&] {
    if (d.rank() == 1)
      d.broadcast({ones({1})});
    else
      d.broadcast({ones({1}), ones({1})});
  });
  EXPECT_NE(msg2.find("the tensor lists differ"), std::string::npos) << msg2;
  EXPECT_EQ(d.all_reduce_sum(1.0), d.world_size());
}

/// Gradient of parameter i on rank r, element j: a value every rank can compute.
double grad_value(int r, size_t i, int64_t j) { return (r + 1) * 0.25 + static_cast<double>(i) - 0.01 * j; }

void run_bucket_case(int64_t bucket_bytes, bool use_mark_ready) {
  const Distributed& d = mpi_group();
  const int W = d.world_size(), r = d.rank();
  std::vector<NamedParameter> params = {
      {"a.weight", zeros({6, 5})}, {"a.bias", zeros({6})},     {"b.weight", zeros({3, 2}, DType::f64)},
      {"c.weight", zeros({40})},   {"only_rank0", zeros({4})}, {"unused", zeros({2})},
      {"strided", zeros({3, 4})}};
  for (auto& [n, p] : params) p.set_requires_grad();
  for (size_t i = 0; i < params.size(); ++i) {
    Tensor& p = params[i].second;
    if (params[i].first == "unused" || (params[i].first == "only_rank0" && r != 0)) continue;
    std::vector<double> v(static_cast<size_t>(p.numel()));
    for (int64_t j = 0; j < p.numel(); ++j) v[static_cast<size_t>(j)] = grad_value(r, i, j);
    Tensor g = from_vector(v, p.shape()).to(p.dtype());
    if (params[i].first == "strided")
      g = from_vector(v, {4, 3}).to(p.dtype()).transpose(0, 1);  // non-contiguous grad
    p.set_grad(g);
  }
  const Tensor a_grad = params[0].second.grad();
  GradientReducer red(d, params, bucket_bytes);
  if (use_mark_ready) {
    for (size_t i = params.size(); i-- > 0;) red.mark_ready(i);
    red.finish();
  } else {
    red.all_reduce_mean();
  }
  EXPECT_TRUE(params[0].second.grad().is_same(a_grad));  // contiguous gradients are reduced in place
  for (size_t i = 0; i < params.size(); ++i) {
    const auto& [name, p] = params[i];
    SCOPED_TRACE(name);
    if (name == "unused") {
      EXPECT_FALSE(p.grad().defined());
      continue;
    }
    ASSERT_TRUE(p.grad().defined());
    EXPECT_EQ(p.grad().dtype(), p.dtype());
    std::vector<double> want(static_cast<size_t>(p.numel()));
    for (int64_t j = 0; j < p.numel(); ++j) {
      double s = 0;
      for (int q = 0; q < W; ++q) s += (name == "only_rank0" && q != 0) ? 0.0 : grad_value(q, i, j);
      want[static_cast<size_t>(j)] = s / W;
    }
    if (name == "strided") {  // element (a, b) of the (3, 4) gradient came from v[b * 3 + a]
      std::vector<double> t(want.size());
      for (int64_t a = 0; a < 3; ++a)
        for (int64_t b = 0; b < 4; ++b)
          t[static_cast<size_t>(a * 4 + b)] = want[static_cast<size_t>(b * 3 + a)];
      want = t;
    }
    EXPECT_TRUE(test::all_close(p.grad(), from_vector(want, p.shape()).to(DType::f64), 1e-6, 1e-6));
  }
}

TEST(MpiGradientReducer, BucketedAllReduceEqualsTheMean) {
  run_bucket_case(64, false);                                    // many small buckets
  run_bucket_case(GradientReducer::kDefaultBucketBytes, false);  // one per dtype
  run_bucket_case(100, true);                                    // started by mark_ready in reverse order
}

TEST(MpiSampler, ShardsOfTheRealRanksPartitionTheGlobalOrder) {
  const Distributed& d = mpi_group();
  const int W = d.world_size();
  const int64_t n = 23, B = 2;
  const std::vector<int64_t> mine = shard_indices(n, 4, 77, d.rank(), W, {.batch_size = B});
  // Every rank the same length (same number of batches: collectives stay matched).
  double len = static_cast<double>(mine.size()), len_max = len;
  d.all_reduce_min(&len, 1);
  d.all_reduce_max(&len_max, 1);
  EXPECT_EQ(len, len_max);
  // Histogram over all ranks equals the histogram of the padded global order.
  std::vector<double> hist(static_cast<size_t>(n), 0.0), want(static_cast<size_t>(n), 0.0);
  for (int64_t i : mine) hist[static_cast<size_t>(i)] += 1;
  hist = d.all_reduce_sum(hist);
  for (int64_t i : global_order(n, 4, 77, W, {.batch_size = B})) want[static_cast<size_t>(i)] += 1;
  EXPECT_EQ(hist, want);
  for (double h : hist) EXPECT_GE(h, 1.0);
}

}  // namespace
}  // namespace kg::train

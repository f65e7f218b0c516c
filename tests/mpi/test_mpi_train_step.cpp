// Under mpirun: data-parallel AdamW steps of Conv1d + BatchNorm1d + ReLU + Conv1d on a global batch of 4
// split over the ranks (2+2, or 1+1+2 with 3 ranks) equal single-process steps on the whole batch when
// BatchNorm is synchronised, and differ with local BatchNorm (so the comparison can fail).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <map>
#include <string>

#include "core/ops.h"
#include "mpi_test_group.h"
#include "nn/activation.h"
#include "nn/batch_norm.h"
#include "nn/conv.h"
#include "nn/sequential.h"
#include "train/adamw.h"
#include "train/distributed_grad.h"

namespace kg::train {
namespace {

using test::mpi_group;

constexpr int64_t kBatch = 4, kIn = 3, kHidden = 8, kOut = 2, kPoints = 16, kSteps = 3;
constexpr uint64_t kModelSeed = 1000;

std::shared_ptr<nn::Sequential> make_model(uint64_t seed) {
  Generator g(seed);
  auto m = std::make_shared<nn::Sequential>();
  // No bias before BatchNorm: its gradient would be ~0 (BN removes the mean), and AdamW's first step
  // (lr * g / |g|) would turn float noise in it into a +-lr difference.
  m->push_back(
      std::make_shared<nn::Conv1d>(nn::Conv1d::Options{.in = kIn, .out = kHidden, .bias = false}, g));
  m->push_back(std::make_shared<nn::BatchNorm1d>(nn::BatchNorm1d::Options{.num_features = kHidden}));
  m->push_back(std::make_shared<nn::ReLU>());
  m->push_back(std::make_shared<nn::Conv1d>(nn::Conv1d::Options{.in = kHidden, .out = kOut}, g));
  return m;
}

struct StepData {
  Tensor x, target;  // (kBatch, kIn, kPoints), (kBatch, kOut, kPoints)
};

StepData step_data(int64_t step) {
  Generator g = Generator::derive(77, {static_cast<uint64_t>(step)});
  return {randn({kBatch, kIn, kPoints}, g, 0.3, 1.5), randn({kBatch, kOut, kPoints}, g)};
}

AdamWOptions adamw_options() {
  AdamWOptions o;
  o.lr = 1e-2;
  o.weight_decay = 1e-2;
  return o;
}

/// loss = scale * sum((y - t)^2); the per-sample mean squared error summed over samples times `scale`.
Tensor loss_of(const Tensor& y, const Tensor& t, double scale) {
  const Tensor d = sub(y, t);
  return mul(sum(mul(d, d)), scale);
}

struct Trace {
  std::vector<std::map<std::string, Tensor>> grads, params;  // per step, cloned
  std::map<std::string, Tensor> buffers;                     // after the last step
};

std::map<std::string, Tensor> snapshot(const std::vector<NamedParameter>& ps, bool grads) {
  std::map<std::string, Tensor> out;
  for (const auto& [n, p] : ps) out[n] = (grads ? p.grad() : p).detach().clone();
  return out;
}

/// One process, the whole batch, plain BatchNorm: the reference.
Trace single_process_reference() {
  auto net = make_model(kModelSeed);
  const auto params = net->named_parameters();
  AdamW opt(params, adamw_options());
  Trace tr;
  for (int64_t s = 0; s < kSteps; ++s) {
    const StepData d = step_data(s);
    opt.zero_grad();
    loss_of(net->forward(d.x), d.target, 1.0 / (kBatch * kOut * kPoints)).backward();
    tr.grads.push_back(snapshot(params, true));
    opt.step();
    tr.params.push_back(snapshot(params, false));
  }
  for (const auto& [n, b] : net->named_buffers()) tr.buffers[n] = b.clone();
  return tr;
}

/// Every rank: its slice of each step's batch, gradients averaged by GradientReducer.
Trace data_parallel(bool sync_bn) {
  const Distributed& dist = mpi_group();
  const int W = dist.world_size(), r = dist.rank();
  const int64_t lo = r * kBatch / W, hi = (r + 1) * kBatch / W;
  // Rank 0 builds the reference's model; the others start from other weights until the broadcast.
  auto net = make_model(r == 0 ? kModelSeed : kModelSeed + 1 + static_cast<uint64_t>(r));
  dist.broadcast_module(*net);
  const auto params = net->named_parameters();
  AdamW opt(params, adamw_options());
  GradientReducer reducer(dist, params, 256);  // small buckets: several of them
  SyncBatchNormScope scope(dist, *net, sync_bn);
  EXPECT_EQ(scope.active(), sync_bn);
  Trace tr;
  for (int64_t s = 0; s < kSteps; ++s) {
    const StepData d = step_data(s);
    opt.zero_grad();
    // Local loss = W / kBatch * sum over local samples of their mean squared error: averaging the ranks'
    // gradients then gives the gradient of the mean over the global batch, also for uneven splits.
    const Tensor y = net->forward(d.x.narrow(0, lo, hi - lo));
    loss_of(y, d.target.narrow(0, lo, hi - lo), static_cast<double>(W) / (kBatch * kOut * kPoints))
        .backward();
    reducer.all_reduce_mean();
    tr.grads.push_back(snapshot(params, true));
    opt.step();
    tr.params.push_back(snapshot(params, false));
  }
  for (const auto& [n, b] : net->named_buffers()) tr.buffers[n] = b.clone();
  return tr;
}

/// max |a - b| / max |b| over one tensor.
double rel_err(const Tensor& a, const Tensor& b) {
  const auto x = a.to_vector<double>(), y = b.to_vector<double>();
  double d = 0, m = 1e-30;
  for (size_t i = 0; i < x.size(); ++i) {
    d = std::max(d, std::fabs(x[i] - y[i]));
    m = std::max(m, std::fabs(y[i]));
  }
  return d / m;
}

/// The largest rel_err over all tensors of all steps.
double worst(const std::vector<std::map<std::string, Tensor>>& got,
             const std::vector<std::map<std::string, Tensor>>& want, std::string* where) {
  double w = 0;
  for (size_t s = 0; s < want.size(); ++s)
    for (const auto& [n, t] : want[s]) {
      const double e = rel_err(got[s].at(n), t);
      if (e > w) {
        w = e;
        *where = str("step ", s, " ", n);
      }
    }
  return w;
}

TEST(MpiTrainStep, SyncBatchNormEqualsSingleProcessBigBatch) {
  const Trace ref = single_process_reference();
  const Trace got = data_parallel(/*sync_bn=*/true);
  std::string where;
  const double g = worst(got.grads, ref.grads, &where);
  EXPECT_LE(g, 1e-5) << "gradients differ most at " << where << " on rank " << mpi_group().rank();
  const double p = worst(got.params, ref.params, &where);
  EXPECT_LE(p, 1e-5) << "parameters differ most at " << where << " on rank " << mpi_group().rank();
  for (const auto& [n, b] : ref.buffers) EXPECT_LE(rel_err(got.buffers.at(n), b), 1e-5) << n;
  if (mpi_group().is_main())
    std::printf(
        "  %d ranks, synchronised BN: max relative error vs one process: gradients %.2g, parameters %.2g\n",
        mpi_group().world_size(), g, p);
  EXPECT_EQ(got.buffers.at("1.num_batches_tracked").item<int64_t>(), kSteps);
}

TEST(MpiTrainStep, LocalBatchNormDiffers) {
  const Trace ref = single_process_reference();
  const Trace got = data_parallel(/*sync_bn=*/false);
  std::string where;
  const double g = worst(got.grads, ref.grads, &where), p = worst(got.params, ref.params, &where);
  EXPECT_GT(g, 1e-3);
  EXPECT_GT(p, 1e-4);
  if (mpi_group().is_main())
    std::printf("  %d ranks, local BN: max relative error vs one process: gradients %.2g, parameters %.2g\n",
                mpi_group().world_size(), g, p);
  EXPECT_GT(rel_err(got.buffers.at("1.running_var"), ref.buffers.at("1.running_var")), 1e-4);
}

}  // namespace
}  // namespace kg::train

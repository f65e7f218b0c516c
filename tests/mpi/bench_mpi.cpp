// kg_bench_mpi: plain timings under mpirun (not a ctest test). Per-rank wall time, minimum over repetitions,
// of (1) GradientReducer::all_reduce_mean for gradient sets of several sizes, and (2) BatchNorm1d forward +
// backward in training mode at a KGpose-like shape, local vs synchronised.
//   mpirun -np 2 --oversubscribe build/tests/mpi/kg_bench_mpi
#include <chrono>
#include <cstdio>

#include "core/ops.h"
#include "nn/batch_norm.h"
#include "train/distributed.h"
#include "train/distributed_grad.h"

namespace {

using Clock = std::chrono::steady_clock;

template <class F>
double min_ms(const kg::train::Distributed& d, int reps, F&& f) {
  double best = 1e300;
  for (int i = 0; i < reps; ++i) {
    d.barrier();
    const auto t0 = Clock::now();
    f();
    const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    best = std::min(best, ms);
  }
  d.all_reduce_max(&best, 1);  // the slowest rank's best
  return best;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace kg;
  train::Distributed d(argc, argv);
  if (d.is_main()) std::printf("%s\n", d.description().c_str());
  // (1) Gradient all-reduce: 50 tensors totalling `total` floats.
  for (int64_t total : {int64_t{1} << 20, int64_t{8} << 20, int64_t{32} << 20}) {
    std::vector<train::NamedParameter> params;
    for (int i = 0; i < 50; ++i) {
      Tensor p = zeros({total / 50});
      p.set_requires_grad();
      p.set_grad(full({total / 50}, 1.0));
      params.emplace_back("p" + std::to_string(i), p);
    }
    for (int64_t bucket : {train::GradientReducer::kDefaultBucketBytes, int64_t{1} << 30}) {
      train::GradientReducer red(d, params, bucket);
      const double ms = min_ms(d, 5, [&] { red.all_reduce_mean(); });
      if (d.is_main())
        std::printf("all_reduce_mean %6.1f MB in %lld bucket(s): %8.2f ms  (%.2f GB/s of gradient)\n",
                    total * 4 / 1e6, static_cast<long long>(red.num_buckets()), ms, total * 4 / 1e6 / ms);
    }
  }
  // (2) BatchNorm1d (B, 64, 12800) per rank, forward + backward.
  const int64_t B = 2, C = 64, N = 12800;
  nn::BatchNorm1d bn({.num_features = C});
  Generator g(1 + static_cast<uint64_t>(d.rank()));
  const Tensor x = randn({B, C, N}, g).set_requires_grad();
  const Tensor gy = randn({B, C, N}, g);
  auto step = [&] {
    Tensor y = bn.forward(x);
    y.backward(gy);
  };
  const double local = min_ms(d, 10, step);
  double synced = 0;
  {
    train::SyncBatchNormScope scope(d, bn, true);
    synced = min_ms(d, 10, step);
  }
  if (d.is_main())
    std::printf("BatchNorm1d (%lld, %lld, %lld) fwd+bwd per rank: local %.2f ms, synchronised %.2f ms\n",
                static_cast<long long>(B), static_cast<long long>(C), static_cast<long long>(N), local,
                synced);
  return 0;
}

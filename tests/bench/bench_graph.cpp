// Feature-space k-NN graph and local graph embedding of KGpose (nn/kgpose/graph_embedding.h), batch 1:
//   knn/<N>/<C>      knn_feature_graph(feats (1, C, N), k = 16)
//   edgeconv/<N>/... one EdgeConv (in 64 -> 64, k = 16) on a precomputed graph, forward or forward+backward
//   lge_<N>_fwd      LocalGraphEmbedding (in 192, width 64, 3 layers, k 16, out 128) inference (eval, no
//   grad) lge_<N>_fwdbwd   the same in train mode, forward + backward of sum(out * g) to every parameter and
//   x kg_bench_graph [--benchmark_filter=...]     threads: OMP_NUM_THREADS (the report uses 2)
// Counters: cpu_est_ms = process CPU time / threads per iteration (the uncontended estimate on a shared
// machine), peak_MB = peak bytes held by live tensors during one pass (core/allocator.h).
#include <benchmark/benchmark.h>

#include "bench_cpu_time.h"
#include "core/allocator.h"
#include "core/ops.h"
#include "core/parallel.h"
#include "nn/kgpose/graph_embedding.h"

namespace {

using namespace kg;

void report(benchmark::State& state, double cpu_s, int64_t peak_bytes) {
  const double it = static_cast<double>(state.iterations());
  state.counters["cpu_est_ms"] = cpu_s / it / num_threads() * 1e3;
  state.counters["peak_MB"] = static_cast<double>(peak_bytes) / 1e6;
  state.counters["threads"] = num_threads();
}

// Runs fn once to warm the allocator cache, then times it.
template <class Fn>
void timed(benchmark::State& state, Fn&& fn) {
  fn();
  reset_peak_stats();
  const int64_t base = allocator_stats().in_use_bytes;
  const double cpu0 = bench::process_cpu_seconds();
  for (auto _ : state) fn();
  report(state, bench::process_cpu_seconds() - cpu0, allocator_stats().peak_in_use_bytes - base);
}

// Args: N, C.
void bm_knn(benchmark::State& state) {
  const int64_t N = state.range(0), C = state.range(1);
  Generator gen(1);
  const Tensor f = randn({1, C, N}, gen);
  timed(state, [&] {
    Tensor idx = nn::kgpose::knn_feature_graph(f, 16);
    benchmark::DoNotOptimize(idx.raw_data());
  });
}

// Args: N, backward (0/1).
void bm_edgeconv(benchmark::State& state) {
  const int64_t N = state.range(0);
  const bool backward = state.range(1) != 0;
  Generator gen(2);
  nn::kgpose::EdgeConv ec(nn::kgpose::EdgeConv::Options{64, 64, 0.1}, gen);
  Tensor x = randn({1, 64, N}, gen);
  const Tensor idx = nn::kgpose::knn_feature_graph(x, 16);
  const Tensor g = randn({1, 64, N}, gen);
  x.set_requires_grad(backward);
  ec.train(backward);
  timed(state, [&] {
    if (backward) {
      sum(mul(ec.forward(x, idx), g)).backward();
      ec.zero_grad();
      x.zero_grad();
    } else {
      NoGradGuard ng;
      benchmark::DoNotOptimize(ec.forward(x, idx).raw_data());
    }
  });
}

void bm_lge(benchmark::State& state, int64_t N, bool backward) {
  Generator gen(3);
  nn::kgpose::LocalGraphEmbedding::Options o;
  o.in = 192;
  o.width = 64;
  o.layers = 3;
  o.k = 16;
  o.out = 128;
  nn::kgpose::LocalGraphEmbedding net(o, gen);
  Tensor x = randn({1, o.in, N}, gen);
  const int64_t M = N / o.sparse_ratio;
  std::vector<int64_t> up(static_cast<size_t>(N));
  for (auto& v : up) v = static_cast<int64_t>(gen.randint(static_cast<uint64_t>(M)));
  const Tensor up_idx = from_vector(up, {1, N, 1});
  const Tensor g = randn({1, o.out, N}, gen);
  x.set_requires_grad(backward);
  net.train(backward);
  timed(state, [&] {
    if (backward) {
      sum(mul(net.forward(x, up_idx), g)).backward();
      net.zero_grad();
      x.zero_grad();
    } else {
      NoGradGuard ng;
      benchmark::DoNotOptimize(net.forward(x, up_idx).raw_data());
    }
  });
}

BENCHMARK(bm_knn)
    ->Name("knn")
    ->ArgsProduct({{2048, 12800}, {32, 64, 192}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->MinTime(0.5);
BENCHMARK(bm_edgeconv)
    ->Name("edgeconv")
    ->ArgsProduct({{2048, 12800}, {0, 1}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->MinTime(0.5);
BENCHMARK_CAPTURE(bm_lge, lge_2048_fwd, 2048, false)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(5);
BENCHMARK_CAPTURE(bm_lge, lge_2048_fwdbwd, 2048, true)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(5);
BENCHMARK_CAPTURE(bm_lge, lge_12800_fwd, 12800, false)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(3);
BENCHMARK_CAPTURE(bm_lge, lge_12800_fwdbwd, 12800, true)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(3);

}  // namespace

BENCHMARK_MAIN();

// Throughput of the hot index/activation ops at RandLA-Net / KGpose shapes, through the op API (checks, index
// conversion and allocation included), in GB/s of compulsory memory traffic against the ~83 GB/s two-thread
// bandwidth (override with KG_MEM_GBS):
//   gather_neighbors fwd: out (B C M K) written + feats (B C N) read + idx (B M K, i64) read;
//   gather_neighbors bwd (the node alone): grad (B C M K) read + grad feats (B C N) written + idx (i32) read;
//   softmax over K / over channels, mish fwd/bwd, max over K: input read + output written.
//   kg_bench_gather [--benchmark_filter=...]   (threads: OMP_NUM_THREADS; ISA: KG_ISA)
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <string>

#include "bench_cpu_time.h"
#include "core/allocator.h"
#include "core/autograd/node.h"
#include "core/ops.h"
#include "core/parallel.h"

namespace {

using kg::Tensor;

double bandwidth_gbs() {
  const char* e = std::getenv("KG_MEM_GBS");
  return e ? std::atof(e) : 83.0;
}

Tensor random_index(int64_t B, int64_t M, int64_t K, int64_t N, uint64_t seed) {
  kg::Generator g(seed);
  Tensor idx = kg::empty({B, M, K}, kg::DType::i64);
  int64_t* p = idx.data<int64_t>();
  // Neighbours of a point are spatially close and so (after RandLA's spatial ordering) near in index: draw
  // around m's position in N to mimic that locality, as a uniform draw would understate cache reuse.
  for (int64_t b = 0; b < B; ++b)
    for (int64_t m = 0; m < M; ++m) {
      const int64_t centre = m * N / M;
      for (int64_t k = 0; k < K; ++k) {
        const int64_t off = static_cast<int64_t>(g.randint(512)) - 256;
        p[(b * M + m) * K + k] = std::min<int64_t>(N - 1, std::max<int64_t>(0, centre + off));
      }
    }
  return idx;
}

Tensor uniform_index(int64_t B, int64_t M, int64_t K, int64_t N, uint64_t seed) {
  kg::Generator g(seed);
  Tensor idx = kg::empty({B, M, K}, kg::DType::i64);
  int64_t* p = idx.data<int64_t>();
  for (int64_t i = 0; i < idx.numel(); ++i) p[i] = static_cast<int64_t>(g.randint(static_cast<uint64_t>(N)));
  return idx;
}

void report(benchmark::State& state, double bytes_per_iter, double cpu_seconds) {
  const double total = bytes_per_iter * static_cast<double>(state.iterations());
  state.counters["GB/s"] = benchmark::Counter(total / 1e9, benchmark::Counter::kIsRate);
  state.counters["pct_bw"] =
      benchmark::Counter(total / 1e9 / bandwidth_gbs() * 100.0, benchmark::Counter::kIsRate);
  // Uncontended estimate on a shared machine: bytes per process CPU-second times the threads used.
  state.counters["cpu_est_GB/s"] = total / 1e9 / cpu_seconds * kg::num_threads();
  state.counters["peak_MiB"] = static_cast<double>(kg::allocator_stats().peak_in_use_bytes) / (1 << 20);
}

// Args: C, N, M, K, locality (1: neighbours near in index, 0: uniform over N).
void bm_gather_neighbors_fwd(benchmark::State& state) {
  const int64_t B = 1, C = state.range(0), N = state.range(1), M = state.range(2), K = state.range(3);
  kg::Generator g(1);
  Tensor feats = kg::randn({B, C, N}, g);
  Tensor idx = state.range(4) ? random_index(B, M, K, N, 2) : uniform_index(B, M, K, N, 2);
  kg::NoGradGuard ng;
  benchmark::DoNotOptimize(kg::gather_neighbors(feats, idx));  // warm the allocator
  kg::reset_peak_stats();
  const double cpu0 = kg::bench::process_cpu_seconds();
  for (auto _ : state) {
    Tensor out = kg::gather_neighbors(feats, idx);
    benchmark::DoNotOptimize(out.data<float>());
    benchmark::ClobberMemory();
  }
  report(state, 4.0 * B * C * M * K + 4.0 * B * C * N + 8.0 * B * M * K,
         kg::bench::process_cpu_seconds() - cpu0);
}

void bm_gather_neighbors_bwd(benchmark::State& state) {
  const int64_t B = 1, C = state.range(0), N = state.range(1), M = state.range(2), K = state.range(3);
  kg::Generator g(1);
  Tensor feats = kg::randn({B, C, N}, g).set_requires_grad();
  Tensor idx = state.range(4) ? random_index(B, M, K, N, 2) : uniform_index(B, M, K, N, 2);
  Tensor out = kg::gather_neighbors(feats, idx);
  Tensor grad = kg::randn(out.shape(), g);
  auto node = out.grad_fn();
  kg::NoGradGuard ng;
  benchmark::DoNotOptimize(node->apply(grad));
  kg::reset_peak_stats();
  const double cpu0 = kg::bench::process_cpu_seconds();
  for (auto _ : state) {
    std::vector<Tensor> gx = node->apply(grad);
    benchmark::DoNotOptimize(gx[0].data<float>());
    benchmark::ClobberMemory();
  }
  report(state, 4.0 * B * C * M * K + 4.0 * B * C * N + 4.0 * B * M * K,
         kg::bench::process_cpu_seconds() - cpu0);
}

void gather_shapes(benchmark::internal::Benchmark* b) {
  // RandLA-Net levels of a 12800-point cloud (FFB6D: 12800 -> 3200 -> 800 -> 200 points, 16 neighbours).
  b->Args({32, 12800, 12800, 16, 1})->Args({64, 12800, 12800, 16, 1})->Args({128, 12800, 3200, 16, 1});
  b->Args({256, 12800, 3200, 16, 1})->Args({256, 3200, 800, 16, 1})->Args({64, 12800, 12800, 16, 0});
  b->Unit(benchmark::kMillisecond)->UseRealTime();
}

// Other hot ops of the point branch and the fusion. Args: shape code.
enum class Hot { softmax_k, softmax_c, log_softmax_c, mish_fwd, mish_bwd, max_k };

void bm_hot(benchmark::State& state, Hot op) {
  kg::Generator g(3);
  // (1, 64, 12800, 16) for the per-neighbour ops (over the last dim K); (1, 64, 240, 320) for channel
  // softmax.
  const bool image = op == Hot::softmax_c || op == Hot::log_softmax_c;
  Tensor x = image ? kg::randn({1, 64, 240, 320}, g) : kg::randn({1, 64, 12800, 16}, g);
  Tensor grad = kg::randn(x.shape(), g);
  std::shared_ptr<kg::autograd::Node> node;
  if (op == Hot::mish_bwd) {
    Tensor xr = x.detach().set_requires_grad();
    node = kg::mish(xr).grad_fn();
  }
  kg::NoGradGuard ng;
  auto run = [&]() -> Tensor {
    switch (op) {
      case Hot::softmax_k: return kg::softmax(x, -1);
      case Hot::softmax_c: return kg::softmax(x, 1);
      case Hot::log_softmax_c: return kg::log_softmax(x, 1);
      case Hot::mish_fwd: return kg::mish(x);
      case Hot::mish_bwd: return node->apply(grad)[0];
      case Hot::max_k: return kg::max(x, -1).values;
    }
    return Tensor();
  };
  benchmark::DoNotOptimize(run());
  kg::reset_peak_stats();
  const double cpu0 = kg::bench::process_cpu_seconds();
  for (auto _ : state) {
    Tensor y = run();
    benchmark::DoNotOptimize(y.raw_data());
    benchmark::ClobberMemory();
  }
  const double n = static_cast<double>(x.numel());
  const double bytes = op == Hot::mish_bwd ? 12.0 * n : op == Hot::max_k ? 4.0 * n + 12.0 * n / 16 : 8.0 * n;
  report(state, bytes, kg::bench::process_cpu_seconds() - cpu0);
}

// k-NN selection: the 16 smallest of 12800 distances for 1024 query rows (topk, streaming path).
void bm_topk_knn(benchmark::State& state) {
  kg::Generator g(4);
  Tensor d = kg::rand({1024, 12800}, g, 0.0, 1.0);
  kg::NoGradGuard ng;
  benchmark::DoNotOptimize(kg::topk(d, 16, -1, false).indices);
  const double cpu0 = kg::bench::process_cpu_seconds();
  for (auto _ : state) {
    kg::ValuesIndices r = kg::topk(d, 16, -1, false);
    benchmark::DoNotOptimize(r.indices.raw_data());
  }
  report(state, 4.0 * static_cast<double>(d.numel()), kg::bench::process_cpu_seconds() - cpu0);
}

}  // namespace

BENCHMARK(bm_gather_neighbors_fwd)->Apply(gather_shapes);
BENCHMARK(bm_gather_neighbors_bwd)->Apply(gather_shapes);
BENCHMARK_CAPTURE(bm_hot, softmax_over_K_64x12800x16, Hot::softmax_k)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(bm_hot, softmax_over_C_64x240x320, Hot::softmax_c)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(bm_hot, log_softmax_over_C_64x240x320, Hot::log_softmax_c)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(bm_hot, mish_fwd_64x12800x16, Hot::mish_fwd)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(bm_hot, mish_bwd_64x12800x16, Hot::mish_bwd)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(bm_hot, max_over_K_64x12800x16, Hot::max_k)->Unit(benchmark::kMillisecond)->UseRealTime();

BENCHMARK(bm_topk_knn)->Unit(benchmark::kMillisecond)->UseRealTime();

BENCHMARK_MAIN();

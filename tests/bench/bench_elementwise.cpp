// Elementwise throughput in GB/s (bytes read + written) against the ~83 GB/s two-thread memory bandwidth,
// split over threads with kg::run_elementwise exactly as the op layer does. 16 Mi floats per operand (64
// MiB), far beyond the caches, so this measures the memory-bound regime.
//   kg_bench_elementwise [--benchmark_filter=...]   (threads: OMP_NUM_THREADS; ISA: KG_ISA)
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <random>
#include <string>
#include <vector>

#include "bench_cpu_time.h"
#include "core/kernels/kernels.h"
#include "core/parallel.h"

namespace {

double bandwidth_gbs() {
  const char* e = std::getenv("KG_MEM_GBS");
  return e ? std::atof(e) : 83.0;
}

enum class Op { add, mul, exp, mish, relu, sum };

void bm_elementwise(benchmark::State& state, Op op) {
  const int64_t n = state.range(0);
  std::mt19937 rng(1);
  std::uniform_real_distribution<float> d(-5.f, 5.f);
  std::vector<float> a(static_cast<size_t>(n)), b(static_cast<size_t>(n)), y(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) a[i] = d(rng), b[i] = d(rng);
  const kg::KernelTable& t = kg::kernels();
  float sink = 0;
  auto run = [&] {
    if (op == Op::sum) {
      std::vector<float> part(64, 0.f);
      kg::parallel_for(0, n, n / 2 + 1, [&](int64_t b0, int64_t e0) {
        part[b0 == 0 ? 0 : 1] = t.sum(a.data() + b0, e0 - b0);
      });
      sink += part[0] + part[1];
      return;
    }
    kg::run_elementwise(n, [&](int64_t b0, int64_t e0) {
      switch (op) {
        case Op::add: t.add(y.data() + b0, a.data() + b0, b.data() + b0, e0 - b0); break;
        case Op::mul: t.mul(y.data() + b0, a.data() + b0, b.data() + b0, e0 - b0); break;
        case Op::exp: t.exp(y.data() + b0, a.data() + b0, e0 - b0); break;
        case Op::mish: t.mish(y.data() + b0, a.data() + b0, e0 - b0); break;
        case Op::relu: t.relu(y.data() + b0, a.data() + b0, e0 - b0); break;
        case Op::sum: break;
      }
    });
  };
  run();
  const double cpu0 = kg::bench::process_cpu_seconds();
  for (auto _ : state) {
    run();
    benchmark::ClobberMemory();
  }
  const double cpu = kg::bench::process_cpu_seconds() - cpu0;
  benchmark::DoNotOptimize(sink);
  const int streams = op == Op::add || op == Op::mul ? 3 : op == Op::sum ? 1 : 2;
  const double bytes = 4.0 * n * streams * state.iterations();
  state.counters["GB/s"] = benchmark::Counter(bytes / 1e9, benchmark::Counter::kIsRate);
  state.counters["pct_bw"] =
      benchmark::Counter(bytes / 1e9 / bandwidth_gbs() * 100.0, benchmark::Counter::kIsRate);
  state.counters["cpu_est_GB/s"] = bytes / 1e9 / cpu * kg::num_threads();
  state.counters["threads"] = kg::num_threads();
  state.SetLabel(kg::isa_name(kg::detected_isa()));
}

}  // namespace

BENCHMARK_CAPTURE(bm_elementwise, add, Op::add)->Arg(1 << 24)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(bm_elementwise, mul, Op::mul)->Arg(1 << 24)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(bm_elementwise, exp, Op::exp)->Arg(1 << 24)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(bm_elementwise, mish, Op::mish)->Arg(1 << 24)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(bm_elementwise, relu, Op::relu)->Arg(1 << 24)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(bm_elementwise, sum, Op::sum)->Arg(1 << 24)->UseRealTime()->Unit(benchmark::kMillisecond);

BENCHMARK_MAIN();

// STREAM-style memory bandwidth (copy, scale, add, triad) over kg::parallel_for, to know what the elementwise
// kernels' GB/s should be compared with on this machine. Arrays of 64 Mi floats (256 MiB each) defeat the
// caches.
#include <benchmark/benchmark.h>

#include <cstring>

#include "core/parallel.h"
#include "core/tensor.h"

namespace {

constexpr int64_t kN = int64_t{1} << 26;

void run(benchmark::State& state, int arrays, void (*body)(float*, const float*, const float*, int64_t)) {
  kg::Tensor a = kg::full({kN}, 1.0), b = kg::full({kN}, 2.0), c = kg::full({kN}, 0.0);
  float* pa = a.data<float>();
  const float* pb = b.data<float>();
  const float* pc = c.data<float>();
  for (auto _ : state) {
    kg::parallel_for(0, kN, 1 << 16, [&](int64_t s, int64_t e) { body(pa + s, pb + s, pc + s, e - s); });
    benchmark::ClobberMemory();
  }
  const double bytes = static_cast<double>(arrays) * kN * sizeof(float);
  state.counters["GB/s"] =
      benchmark::Counter(bytes * static_cast<double>(state.iterations()) / 1e9, benchmark::Counter::kIsRate);
  state.counters["threads"] = kg::num_threads();
}

void copy_body(float* y, const float* x, const float*, int64_t n) {
  std::memcpy(y, x, static_cast<size_t>(n) * 4);
}
void scale_body(float* y, const float* x, const float*, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = 3.0f * x[i];
}
void add_body(float* y, const float* x, const float* z, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = x[i] + z[i];
}
void triad_body(float* y, const float* x, const float* z, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = x[i] + 3.0f * z[i];
}

void BM_StreamCopy(benchmark::State& s) { run(s, 2, copy_body); }
void BM_StreamScale(benchmark::State& s) { run(s, 2, scale_body); }
void BM_StreamAdd(benchmark::State& s) { run(s, 3, add_body); }
void BM_StreamTriad(benchmark::State& s) { run(s, 3, triad_body); }

}  // namespace

BENCHMARK(BM_StreamCopy)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_StreamScale)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_StreamAdd)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_StreamTriad)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK_MAIN();

// Op-level throughput (the ops of core/ops, i.e. checks + kernels + autograd node, not the bare kernels):
//   conv2d 3x3 pad 1, 64 -> 64 on 1x64x240x320: forward and forward + backward (both backward passes),
//   GFLOP/s; batch_norm (training) on (1, 64, 240, 320) and (51200, 64), and at the network's shapes (the
//   bn_* cases: RGB branch (B, C, H, W), RandLA-Net-like (B, C, N, K)): forward and forward + backward, GB/s
//   of the minimum traffic (forward reads x and writes y: 8 bytes per element; backward reads x, gy, writes
//   gx: 12).
// Backward runs the op's node directly (y.grad_fn()->apply(gy)), without the engine's copy into .grad.
// "cpu_est" = work per process CPU-second times the thread count: the uncontended rate on a shared machine.
//   kg_bench_ops [--benchmark_filter=...]   (threads: OMP_NUM_THREADS, default all cores)
#include <benchmark/benchmark.h>

#include "bench_cpu_time.h"
#include "core/allocator.h"
#include "core/autograd/node.h"
#include "core/ops.h"
#include "core/parallel.h"

namespace {

using namespace kg;

void report(benchmark::State& state, double work_per_iter, const char* unit, double cpu_s) {
  const double total = work_per_iter * static_cast<double>(state.iterations());
  state.counters[unit] = benchmark::Counter(total / 1e9, benchmark::Counter::kIsRate);
  state.counters[std::string("cpu_est_") + unit] = total / 1e9 / cpu_s * num_threads();
  state.counters["peak_MiB"] = static_cast<double>(allocator_stats().peak_in_use_bytes) / (1 << 20);
  state.counters["threads"] = num_threads();
}

void bm_conv2d(benchmark::State& state, bool backward) {
  Generator g(1);
  Tensor x = randn({1, 64, 240, 320}, g), w = randn({64, 64, 3, 3}, g, 0, 0.05), b = randn({64}, g);
  if (backward) {
    x.set_requires_grad();
    w.set_requires_grad();
    b.set_requires_grad();
  }
  Tensor gy = randn({1, 64, 240, 320}, g);
  auto step = [&] {
    Tensor y = conv2d(x, w, b, 1, 1);
    if (backward) {
      std::vector<Tensor> gs = y.grad_fn()->apply(gy);
      benchmark::DoNotOptimize(gs[0].raw_data());
    }
    benchmark::DoNotOptimize(y.raw_data());
  };
  step();  // warm the allocator cache and the kernels' workspaces
  reset_peak_stats();
  const double cpu0 = bench::process_cpu_seconds();
  for (auto _ : state) step();
  const double flops = 2.0 * 64 * 240 * 320 * 64 * 9 * (backward ? 3 : 1);
  report(state, flops, "GFLOP/s", bench::process_cpu_seconds() - cpu0);
}

void bm_batch_norm(benchmark::State& state, bool backward, Shape shape) {
  Generator g(2);
  const int64_t C = shape[1];
  Tensor x = randn(shape, g, 1.0, 2.0), w = randn({C}, g), b = randn({C}, g);
  Tensor rm = zeros({C}), rv = ones({C});
  if (backward) {
    x.set_requires_grad();
    w.set_requires_grad();
    b.set_requires_grad();
  }
  Tensor gy = randn(x.shape(), g);
  auto step = [&] {
    Tensor y = batch_norm(x, w, b, rm, rv, /*training=*/true);
    if (backward) {
      std::vector<Tensor> gs = y.grad_fn()->apply(gy);
      benchmark::DoNotOptimize(gs[0].raw_data());
    }
    benchmark::DoNotOptimize(y.raw_data());
  };
  step();
  reset_peak_stats();
  const double cpu0 = bench::process_cpu_seconds();
  for (auto _ : state) step();
  const double bytes = static_cast<double>(x.numel()) * 4.0 * (backward ? 5 : 2);
  report(state, bytes, "GB/s", bench::process_cpu_seconds() - cpu0);
}

// Bilinear 4x upsampling (a decoder/PSP shape): GB/s of the output written (and its gradient read).
void bm_bilinear(benchmark::State& state, bool backward) {
  Generator g(4);
  Tensor x = randn({1, 256, 60, 80}, g);
  if (backward) x.set_requires_grad();
  Tensor gy = randn({1, 256, 240, 320}, g);
  auto step = [&] {
    Tensor y = upsample_bilinear2d(x, 240, 320, false);
    if (backward) benchmark::DoNotOptimize(y.grad_fn()->apply(gy)[0].raw_data());
    benchmark::DoNotOptimize(y.raw_data());
  };
  step();
  reset_peak_stats();
  const double cpu0 = bench::process_cpu_seconds();
  for (auto _ : state) step();
  const double bytes = static_cast<double>(gy.numel()) * 4.0 * (backward ? 2 : 1);
  report(state, bytes, "GB/s", bench::process_cpu_seconds() - cpu0);
}

// Reference point for the batch_norm figures on a shared machine: one elementwise pass (y = 2 x) over the
// same tensor, 8 bytes per element.
void bm_mul_scalar_reference(benchmark::State& state) {
  Generator g(3);
  Tensor x = randn({1, 64, 240, 320}, g);
  benchmark::DoNotOptimize(mul(x, 2.0).raw_data());
  reset_peak_stats();
  const double cpu0 = bench::process_cpu_seconds();
  for (auto _ : state) {
    Tensor y = mul(x, 2.0);
    benchmark::DoNotOptimize(y.raw_data());
  }
  report(state, static_cast<double>(x.numel()) * 8.0, "GB/s", bench::process_cpu_seconds() - cpu0);
}

BENCHMARK_CAPTURE(bm_conv2d, fwd_1x64x240x320_3x3_64, false)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(bm_conv2d, fwd_bwd_1x64x240x320_3x3_64, true)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(bm_batch_norm, fwd_1x64x240x320, false, Shape{1, 64, 240, 320})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(bm_batch_norm, fwd_bwd_1x64x240x320, true, Shape{1, 64, 240, 320})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
// BatchNorm1d layout (rows, C): one value per (row, channel), the batch-major path.
BENCHMARK_CAPTURE(bm_batch_norm, fwd_bwd_51200x64, true, Shape{51200, 64})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
// The network's BatchNorm shapes: RGB branch (B, C, H, W) and RandLA-Net-like (B, C, N, K). Compare the CPU
// column single-threaded (OMP_NUM_THREADS=1 kg_bench_ops --benchmark_filter=bn_ --benchmark_repetitions=5).
BENCHMARK_CAPTURE(bm_batch_norm, bn_fwd_4x16x60x80, false, Shape{4, 16, 60, 80})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(bm_batch_norm, bn_fwd_bwd_4x16x60x80, true, Shape{4, 16, 60, 80})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(bm_batch_norm, bn_fwd_4x64x30x40, false, Shape{4, 64, 30, 40})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(bm_batch_norm, bn_fwd_bwd_4x64x30x40, true, Shape{4, 64, 30, 40})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(bm_batch_norm, bn_fwd_4x128x15x20, false, Shape{4, 128, 15, 20})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(bm_batch_norm, bn_fwd_bwd_4x128x15x20, true, Shape{4, 128, 15, 20})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(bm_batch_norm, bn_fwd_4x256x15x20, false, Shape{4, 256, 15, 20})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(bm_batch_norm, bn_fwd_bwd_4x256x15x20, true, Shape{4, 256, 15, 20})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(bm_batch_norm, bn_fwd_4x32x2048x16, false, Shape{4, 32, 2048, 16})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(bm_batch_norm, bn_fwd_bwd_4x32x2048x16, true, Shape{4, 32, 2048, 16})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(bm_batch_norm, bn_fwd_4x64x512x16, false, Shape{4, 64, 512, 16})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(bm_batch_norm, bn_fwd_bwd_4x64x512x16, true, Shape{4, 64, 512, 16})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(bm_bilinear, fwd_256x60x80_to_240x320, false)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(bm_bilinear, fwd_bwd_256x60x80_to_240x320, true)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(bm_mul_scalar_reference)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();

// Forward and forward+backward time and peak tensor memory of the two FFB6D branches (nn/kgpose/):
// RGB (ResNet34-PSP encoder-decoder) at 480x640 and 120x160, RandLA-Net at 12,800 and 2,048 points, batch 1.
//   kg_bench_nn [--benchmark_filter=...]     threads: OMP_NUM_THREADS (the report uses 2)
// "fwd" is inference (eval mode, NoGradGuard); "fwdbwd" is a training step's forward (train mode: batch-stat
// BatchNorm, dropout) plus backward of sum(out * g) to every parameter. Counters: peak_MB = peak bytes held
// by live tensors (core/allocator.h) during one pass; conv_GFLOP/s = the RGB branch's convolution flops (2 x
// MACs, x3 for fwd+bwd) per wall second; cpu_est_ms = process CPU time / threads (the uncontended estimate on
// a shared machine); os_allocs/it = allocations that went to the OS per pass (0 once the cache is warm).
#include <benchmark/benchmark.h>

#include <memory>

#include "bench_cpu_time.h"
#include "core/allocator.h"
#include "core/ops.h"
#include "core/parallel.h"
#include "nn/kgpose/pspnet.h"
#include "nn/kgpose/randla_net.h"

namespace {

using namespace kg;

// 2 x MACs of every convolution of the RGB branch (width 1) on an H x W input (H, W multiples of 8).
double rgb_conv_flops(int64_t H, int64_t W) {
  auto conv = [](double cin, double cout, double k, int64_t oh, int64_t ow) {
    return 2.0 * cin * cout * k * k * static_cast<double>(oh) * static_cast<double>(ow);
  };
  double f = conv(3, 64, 7, H / 2, W / 2);
  const int64_t h4 = H / 4, w4 = W / 4, h8 = H / 8, w8 = W / 8;
  f += 6 * conv(64, 64, 3, h4, w4);  // layer1
  f += conv(64, 128, 3, h8, w8) + 7 * conv(128, 128, 3, h8, w8) + conv(64, 128, 1, h8, w8);
  f += conv(128, 256, 3, h8, w8) + 11 * conv(256, 256, 3, h8, w8) + conv(128, 256, 1, h8, w8);
  f += conv(256, 512, 3, h8, w8) + 5 * conv(512, 512, 3, h8, w8) + conv(256, 512, 1, h8, w8);
  f += conv(512, 512, 1, 1, 1) + conv(512, 512, 1, 2, 2) + conv(512, 512, 1, 3, 3) + conv(512, 512, 1, 6, 6);
  f += conv(2560, 1024, 1, h8, w8);                                                          // PSP bottleneck
  f += conv(1024, 256, 3, h4, w4) + conv(256, 64, 3, H / 2, W / 2) + conv(64, 64, 3, H, W);  // up_1..3
  f += conv(64, 64, 1, H / 2, W / 2) + conv(64, 64, 1, H, W);                                // final, twice
  return f;
}

void report(benchmark::State& state, double cpu_s, int64_t peak_bytes, double flops, int64_t os_allocs) {
  const double it = static_cast<double>(state.iterations());
  state.counters["os_allocs/it"] = static_cast<double>(os_allocs) / it;
  state.counters["cpu_est_ms"] = cpu_s / it / num_threads() * 1e3;
  state.counters["peak_MB"] = static_cast<double>(peak_bytes) / 1e6;
  state.counters["threads"] = num_threads();
  if (flops > 0)
    state.counters["conv_GFLOP/s"] = benchmark::Counter(flops * it / 1e9, benchmark::Counter::kIsRate);
}

void bm_rgb(benchmark::State& state, int64_t H, int64_t W, bool backward) {
  Generator gen(1);
  nn::RgbBranch net(nn::RgbBranchOptions{}, gen);
  Tensor x = randn({1, 3, H, W}, gen);
  Tensor g = randn({1, 64, H, W}, gen);
  net.train(backward);
  auto run = [&] {
    if (backward) {
      nn::RgbFeatures f = net.forward(x);
      sum(mul(f.up[3], g)).backward();
    } else {
      NoGradGuard ng;
      nn::RgbFeatures f = net.forward(x);
      benchmark::DoNotOptimize(f.up[3].raw_data());
    }
  };
  run();  // warm the allocator cache and kernel workspaces
  net.zero_grad();
  reset_peak_stats();
  const int64_t base = allocator_stats().in_use_bytes;
  const int64_t os0 = allocator_stats().num_os_allocs;
  const double cpu0 = bench::process_cpu_seconds();
  for (auto _ : state) {
    run();
    net.zero_grad();
  }
  report(state, bench::process_cpu_seconds() - cpu0, allocator_stats().peak_in_use_bytes - base,
         rgb_conv_flops(H, W) * (backward ? 3.0 : 1.0), allocator_stats().num_os_allocs - os0);
}

nn::RandlaInputs randla_inputs(const nn::RandlaConfig& c, int64_t N, Generator& gen) {
  nn::RandlaInputs in;
  in.features = randn({1, c.in_c, N}, gen);
  int64_t n = N;
  for (int64_t i = 0; i < c.num_layers; ++i) {
    const int64_t m = n / c.sub_sampling_ratio[i];
    in.xyz.push_back(rand({1, n, 3}, gen));
    std::vector<int64_t> nb(static_cast<size_t>(n * c.k_n)), ip(static_cast<size_t>(n));
    for (auto& v : nb) v = static_cast<int64_t>(gen.randint(static_cast<uint64_t>(n)));
    for (auto& v : ip) v = static_cast<int64_t>(gen.randint(static_cast<uint64_t>(m)));
    Tensor neigh = from_vector(nb, {1, n, c.k_n});
    in.neigh_idx.push_back(neigh);
    in.sub_idx.push_back(neigh.slice(1, 0, m).contiguous());
    in.interp_idx.push_back(from_vector(ip, {1, n, 1}));
    n = m;
  }
  return in;
}

void bm_randla(benchmark::State& state, int64_t N, bool backward) {
  Generator gen(2);
  nn::RandlaConfig c;
  c.num_points = N;
  nn::RandlaNet net(c, gen);
  nn::RandlaInputs in = randla_inputs(c, N, gen);
  Tensor g = randn({1, 64, N}, gen);
  net.train(backward);
  auto run = [&] {
    if (backward) {
      nn::RandlaFeatures f = net.forward(in);
      sum(mul(f.dec[3], g)).backward();
    } else {
      NoGradGuard ng;
      nn::RandlaFeatures f = net.forward(in);
      benchmark::DoNotOptimize(f.dec[3].raw_data());
    }
  };
  run();
  net.zero_grad();
  reset_peak_stats();
  const int64_t base = allocator_stats().in_use_bytes;
  const int64_t os0 = allocator_stats().num_os_allocs;
  const double cpu0 = bench::process_cpu_seconds();
  for (auto _ : state) {
    run();
    net.zero_grad();
  }
  report(state, bench::process_cpu_seconds() - cpu0, allocator_stats().peak_in_use_bytes - base, 0.0,
         allocator_stats().num_os_allocs - os0);
}

BENCHMARK_CAPTURE(bm_rgb, rgb_120x160_fwd, 120, 160, false)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(5);
BENCHMARK_CAPTURE(bm_rgb, rgb_120x160_fwdbwd, 120, 160, true)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(5);
BENCHMARK_CAPTURE(bm_rgb, rgb_480x640_fwd, 480, 640, false)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(2);
BENCHMARK_CAPTURE(bm_rgb, rgb_480x640_fwdbwd, 480, 640, true)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(2);
BENCHMARK_CAPTURE(bm_randla, randla_2048_fwd, 2048, false)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(5);
BENCHMARK_CAPTURE(bm_randla, randla_2048_fwdbwd, 2048, true)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(5);
BENCHMARK_CAPTURE(bm_randla, randla_12800_fwd, 12800, false)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(3);
BENCHMARK_CAPTURE(bm_randla, randla_12800_fwdbwd, 12800, true)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(3);

}  // namespace

BENCHMARK_MAIN();

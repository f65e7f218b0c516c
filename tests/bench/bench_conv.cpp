// conv2d throughput (GFLOP/s, % of peak) forward and forward+backward (input + weight + bias grads) at the
// ResNet34-PSP shapes of a 480x640 input and the 64->64 3x3 240x320 target. Counts 2*MACs per pass, so
// forward+backward = 3 x forward flops. Also reports the process's peak RSS.
//   kg_bench_conv [--benchmark_filter=...]   (threads: OMP_NUM_THREADS; ISA: KG_ISA)
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

#include "bench_cpu_time.h"
#include "core/kernels/conv.h"
#include "core/kernels/kernels.h"
#include "core/kernels/tuning.h"
#include "core/parallel.h"

namespace {

// Per-thread CPU time of one call, minimum over the benchmark's iterations: on the shared machine this is the
// figure least disturbed by other jobs (with OMP_NUM_THREADS=1 it is the whole call's CPU cost).
inline double thread_cpu_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

double peak_gflops() {
  const char* e = std::getenv("KG_PEAK_GFLOPS");
  return e ? std::atof(e) : 455.0;
}
double max_rss_mb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss / 1024.0;
}

std::vector<float> random_vec(int64_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> d(-1.f, 1.f);
  std::vector<float> v(static_cast<size_t>(n));
  for (auto& x : v) x = d(rng);
  return v;
}

kg::Conv2dShape make(int64_t C, int64_t H, int64_t W, int64_t O, int64_t K, int64_t stride, int64_t pad,
                     int64_t dil) {
  kg::Conv2dShape s;
  s.B = 1, s.C = C, s.H = H, s.W = W, s.O = O, s.KH = K, s.KW = K;
  s.stride_h = s.stride_w = stride;
  s.pad_h = s.pad_w = pad;
  s.dil_h = s.dil_w = dil;
  return s;
}

// pass: 0 forward, 1 forward + both backward, 2 backward input only, 3 backward weight (+bias) only.
// winograd false: the shapes Winograd takes run on the direct / grid / GEMM paths instead (true: as
// KG_CONV_WINOGRAD says).
void bm_conv_pass(benchmark::State& state, kg::Conv2dShape s, int pass, bool winograd = true) {
  const bool was_enabled = kg::kernels_detail::kernel_tuning().conv_winograd;
  if (!winograd) kg::kernels_detail::kernel_tuning().conv_winograd = false;
  auto x = random_vec(s.B * s.C * s.H * s.W, 1), w = random_vec(s.O * s.C * s.KH * s.KW, 2);
  auto bias = random_vec(s.O, 3), gy = random_vec(s.B * s.O * s.OH() * s.OW(), 4);
  std::vector<float> y(gy.size()), gx(x.size()), gw(w.size()), gb(s.O);
  auto run = [&] {
    if (pass <= 1) kg::conv2d_forward(y.data(), x.data(), w.data(), bias.data(), s);
    if (pass == 1 || pass == 2) kg::conv2d_backward_input(gx.data(), gy.data(), w.data(), s);
    if (pass == 1 || pass == 3) kg::conv2d_backward_weight(gw.data(), gb.data(), gy.data(), x.data(), s);
  };
  run();  // warm the workspaces
  const double cpu0 = kg::bench::process_cpu_seconds();
  double min_thread = 1e30, min_wall = 1e30;
  for (auto _ : state) {
    const double t0 = thread_cpu_seconds();
    const auto w0 = std::chrono::steady_clock::now();
    run();
    benchmark::ClobberMemory();
    min_wall =
        std::min(min_wall, std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count());
    min_thread = std::min(min_thread, thread_cpu_seconds() - t0);
  }
  const double cpu = kg::bench::process_cpu_seconds() - cpu0;
  const double flops = s.flops() * (pass == 1 ? 3.0 : 1.0);
  // Best single call: flops per CPU-second of the calling thread (= the whole call with one thread), and
  // wall.
  state.counters["min_thread_GFLOP/s"] = flops / 1e9 / min_thread;
  state.counters["best_wall_GFLOP/s"] = flops / 1e9 / min_wall;
  // Uncontended estimate: flops per process CPU-second times the thread count.
  state.counters["cpu_est_GFLOP/s"] = flops * state.iterations() / 1e9 / cpu * kg::num_threads();
  state.counters["GFLOP/s"] =
      benchmark::Counter(flops * state.iterations() / 1e9, benchmark::Counter::kIsRate);
  state.counters["pct_peak"] = benchmark::Counter(flops * state.iterations() / 1e9 / peak_gflops() * 100.0,
                                                  benchmark::Counter::kIsRate);
  state.counters["maxrss_MB"] = max_rss_mb();
  state.counters["threads"] = kg::num_threads();
  state.SetLabel(kg::isa_name(kg::detected_isa()));
  kg::kernels_detail::kernel_tuning().conv_winograd = was_enabled;
}

#define KG_CONV_BENCH(name, shape)                                                                     \
  BENCHMARK_CAPTURE(bm_conv_pass, name##_fwd, shape, 0)->Unit(benchmark::kMillisecond)->UseRealTime(); \
  BENCHMARK_CAPTURE(bm_conv_pass, name##_fwdbwd, shape, 1)->Unit(benchmark::kMillisecond)->UseRealTime()
// The two backward passes alone.
#define KG_CONV_BENCH_BWD(name, shape)                              \
  BENCHMARK_CAPTURE(bm_conv_pass, name##_bwd_input_only, shape, 2)  \
      ->Unit(benchmark::kMillisecond)                               \
      ->UseRealTime();                                              \
  BENCHMARK_CAPTURE(bm_conv_pass, name##_bwd_weight_only, shape, 3) \
      ->Unit(benchmark::kMillisecond)                               \
      ->UseRealTime()

// The same passes with Winograd switched off (the direct / grid paths), for comparison.
#define KG_CONV_BENCH_NO_WINOGRAD(name, shape)                                \
  BENCHMARK_CAPTURE(bm_conv_pass, name##_fwd_no_winograd, shape, 0, false)    \
      ->Unit(benchmark::kMillisecond)                                         \
      ->UseRealTime();                                                        \
  BENCHMARK_CAPTURE(bm_conv_pass, name##_fwdbwd_no_winograd, shape, 1, false) \
      ->Unit(benchmark::kMillisecond)                                         \
      ->UseRealTime()

KG_CONV_BENCH(target_64x240x320_3x3, make(64, 240, 320, 64, 3, 1, 1, 1));
KG_CONV_BENCH_BWD(target, make(64, 240, 320, 64, 3, 1, 1, 1));
KG_CONV_BENCH_NO_WINOGRAD(target_64x240x320_3x3, make(64, 240, 320, 64, 3, 1, 1, 1));
KG_CONV_BENCH(conv1_3x480x640_7x7s2, make(3, 480, 640, 64, 7, 2, 3, 1));
KG_CONV_BENCH(layer1_64x120x160_3x3, make(64, 120, 160, 64, 3, 1, 1, 1));
KG_CONV_BENCH(layer2_128x60x80_3x3, make(128, 60, 80, 128, 3, 1, 1, 1));
KG_CONV_BENCH(layer3_256x60x80_3x3d2, make(256, 60, 80, 256, 3, 1, 2, 2));
KG_CONV_BENCH(layer4_512x60x80_3x3d4, make(512, 60, 80, 512, 3, 1, 4, 4));
KG_CONV_BENCH_BWD(layer4, make(512, 60, 80, 512, 3, 1, 4, 4));
// The decoder and PSP bottleneck at a 480x640 input: with layer4 they are most of the branch's time (up_1
// alone is 90 GFLOP forward).
KG_CONV_BENCH(up1_1024x120x160_3x3, make(1024, 120, 160, 256, 3, 1, 1, 1));
KG_CONV_BENCH_BWD(up1, make(1024, 120, 160, 256, 3, 1, 1, 1));
KG_CONV_BENCH(up2_256x240x320_3x3, make(256, 240, 320, 64, 3, 1, 1, 1));
KG_CONV_BENCH_BWD(up2, make(256, 240, 320, 64, 3, 1, 1, 1));
KG_CONV_BENCH(up3_64x480x640_3x3, make(64, 480, 640, 64, 3, 1, 1, 1));
KG_CONV_BENCH_BWD(up3, make(64, 480, 640, 64, 3, 1, 1, 1));
KG_CONV_BENCH(psp_2560x60x80_1x1, make(2560, 60, 80, 1024, 1, 1, 0, 1));
KG_CONV_BENCH(final_64x480x640_1x1, make(64, 480, 640, 64, 1, 1, 0, 1));
// The largest convolutions of the RGB branch at a 120x160 input (the 242 ms fwd+bwd target): layer1
// at 30x40, layer3/layer4 at 15x20, the decoder's up_1 (1024->256 at 30x40) and up_3 (64->64 at 120x160), and
// the PSP bottleneck (1x1 2560->1024 at 15x20).
KG_CONV_BENCH(small_layer1_64x30x40_3x3, make(64, 30, 40, 64, 3, 1, 1, 1));
KG_CONV_BENCH(small_layer3_256x15x20_3x3, make(256, 15, 20, 256, 3, 1, 1, 1));
KG_CONV_BENCH(small_layer4_512x15x20_3x3, make(512, 15, 20, 512, 3, 1, 1, 1));
KG_CONV_BENCH_BWD(small_layer4, make(512, 15, 20, 512, 3, 1, 1, 1));
KG_CONV_BENCH(small_up1_1024x30x40_3x3, make(1024, 30, 40, 256, 3, 1, 1, 1));
KG_CONV_BENCH(small_psp_2560x15x20_1x1, make(2560, 15, 20, 1024, 1, 1, 0, 1));
KG_CONV_BENCH(small_up3_64x120x160_3x3, make(64, 120, 160, 64, 3, 1, 1, 1));

}  // namespace

BENCHMARK_MAIN();

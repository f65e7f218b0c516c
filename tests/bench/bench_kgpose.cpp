// The assembled KGposeNet (issue 4's benchmark): parameter count, inference latency (eval mode, NoGradGuard,
// predicted labels, plus the per-class pose selection of predict()) and a training forward+backward (train
// mode, ground-truth labels, backward of sum over the outputs times fixed random weights, which reaches every
// parameter), peak tensor memory, at the paper preset (480x640, 12,800 points) and the small preset
// (120x160, 2,048 points), batch 1. Inputs are random but valid index tables (tests/nn/kgpose_test_inputs.h):
// the cost does not depend on the table values.
//   kg_bench_kgpose [--benchmark_filter=...]     threads: OMP_NUM_THREADS (the report uses 2)
// Counters: params_M, peak_MB (peak bytes held by live tensors during one pass, core/allocator.h),
// cpu_est_ms (process CPU time / threads: the uncontended estimate on a shared machine).
#include <benchmark/benchmark.h>

#include "../nn/kgpose_test_inputs.h"
#include "bench_cpu_time.h"
#include "core/allocator.h"
#include "core/autograd/grad_mode.h"
#include "core/ops.h"
#include "core/parallel.h"

namespace {

using namespace kg;
using nn::kgpose::KGposeConfig;

void bm_kgpose(benchmark::State& state, KGposeConfig cfg, bool backward) {
  Generator gen(1);
  nn::kgpose::KGposeNet net(cfg, gen);
  net.set_model_keypoints(randn({cfg.num_classes, cfg.num_keypoints, 3}, gen, 0.0, 0.05));
  nn::kgpose::KGposeInputs in = test::random_kgpose_inputs(cfg, 1, gen);
  int64_t params = 0;
  for (const auto& [name, p] : net.named_parameters()) params += p.numel();
  Tensor g_seg, g_kp, g_R, g_t;
  net.train(backward);
  auto run = [&] {
    if (backward) {
      const nn::kgpose::KGposeOutputs o = net.forward(in);
      if (!g_seg.defined()) {
        g_seg = randn(o.seg_logits.shape(), gen);
        g_kp = randn(o.kp_offsets.shape(), gen);
        g_R = randn(o.R.shape(), gen);
        g_t = randn(o.t.shape(), gen);
      }
      const Tensor loss = add(add(sum(mul(o.seg_logits, g_seg)), sum(mul(o.kp_offsets, g_kp))),
                              add(sum(mul(o.R, g_R)), sum(mul(o.t, g_t))));
      loss.backward();
    } else {
      const auto det = net.predict(in);
      benchmark::DoNotOptimize(det.data());
    }
  };
  run();  // warm the allocator cache and kernel workspaces
  net.zero_grad();
  reset_peak_stats();
  const int64_t base = allocator_stats().in_use_bytes;
  const double cpu0 = bench::process_cpu_seconds();
  for (auto _ : state) {
    run();
    net.zero_grad();
  }
  const double it = static_cast<double>(state.iterations());
  state.counters["params_M"] = static_cast<double>(params) / 1e6;
  state.counters["peak_MB"] = static_cast<double>(allocator_stats().peak_in_use_bytes - base) / 1e6;
  state.counters["cpu_est_ms"] = (bench::process_cpu_seconds() - cpu0) / it / num_threads() * 1e3;
  state.counters["threads"] = num_threads();
}

BENCHMARK_CAPTURE(bm_kgpose, small_infer, KGposeConfig::small(), false)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(5);
BENCHMARK_CAPTURE(bm_kgpose, small_fwdbwd, KGposeConfig::small(), true)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(5);
BENCHMARK_CAPTURE(bm_kgpose, paper_infer, KGposeConfig::paper(), false)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(2);
BENCHMARK_CAPTURE(bm_kgpose, paper_fwdbwd, KGposeConfig::paper(), true)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(2);

}  // namespace

BENCHMARK_MAIN();

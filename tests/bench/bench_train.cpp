// Training-side costs: one AdamW step over a KGpose-sized parameter set, and the loss terms' forward +
// backward at the paper preset (B=4, N=12,800, 22 classes, 8 keypoints, 500 model points) and at the
// synthetic preset (B=4, N=2,048, 200 model points).
//   kg_bench_train [--benchmark_filter=...]     threads: OMP_NUM_THREADS
// Counter cpu_est_ms = process CPU time / threads (the uncontended estimate on a shared machine).
#include <benchmark/benchmark.h>

#include "bench_cpu_time.h"
#include "core/ops.h"
#include "core/parallel.h"
#include "train/adamw.h"
#include "train/losses.h"

namespace {

using namespace kg;

// ~34 M parameters in 120 tensors (ResNet34-like sizes plus 1-D BN vectors), f32, with gradients.
void BM_AdamWStep(benchmark::State& state) {
  Generator g(1);
  std::vector<train::NamedParameter> ps;
  const int64_t total = state.range(0);
  int64_t n = 0;
  for (int i = 0; n < total; ++i) {
    const int64_t sz = std::min<int64_t>(total - n, 560000);
    Tensor w = randn({sz / 16, 16}, g);
    w.set_requires_grad(true);
    w.set_grad(randn({sz / 16, 16}, g));
    ps.emplace_back("layer" + std::to_string(i) + ".conv.weight", w);
    Tensor b = randn({256}, g);
    b.set_requires_grad(true);
    b.set_grad(randn({256}, g));
    ps.emplace_back("layer" + std::to_string(i) + ".bn.weight", b);
    n += sz / 16 * 16 + 256;
  }
  train::AdamW opt(ps, train::AdamWOptions{});
  opt.step();  // allocates the moment buffers (first-touch page faults are not the steady state)
  const double c0 = bench::process_cpu_seconds();
  for (auto _ : state) opt.step();
  const double cpu = bench::process_cpu_seconds() - c0;
  state.counters["params_M"] = n / 1e6;
  state.counters["cpu_est_ms"] = cpu * 1e3 / state.iterations() / num_threads();
  state.SetBytesProcessed(state.iterations() * n * 4 * 7);  // p, g, m, v read; p, m, v written
}
BENCHMARK(BM_AdamWStep)->Arg(34000000)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(3.0);

// All loss terms forward + backward. Args: N points, P model points. B = 4, 3 objects per frame.
void BM_LossesFwdBwd(benchmark::State& state) {
  const int64_t B = 4, C = 22, K = 8, N = state.range(0), P = state.range(1), O = 12;
  Generator g(2);
  auto leaf = [](Tensor t) {
    t.set_requires_grad(true);
    return t;
  };
  train::LossInputs in;
  in.seg_logits = leaf(randn({B, C, N}, g));
  std::vector<int64_t> lab(B * N);
  for (auto& l : lab) l = static_cast<int64_t>(g.randint(4));
  in.labels = from_vector<int64_t>(lab, {B, N});
  in.kp_offsets_pred = leaf(randn({B, K, N, 3}, g));
  in.kp_offsets_target = randn({B, K, N, 3}, g);
  in.t_pred = leaf(randn({B, N, 3}, g));
  in.t_target = randn({B, N, 3}, g);
  in.R_pred = leaf(randn({O, 3, 3}, g));
  in.R_gt = randn({O, 3, 3}, g);
  in.model_points = randn({O, P, 3}, g, 0, 0.05);
  in.symmetric.assign(O, false);
  in.symmetric[1] = in.symmetric[5] = true;  // a symmetric object in two of the frames
  const train::LossWeights w;
  const double c0 = bench::process_cpu_seconds();
  for (auto _ : state) {
    train::LossTerms t = train::compute_losses(in, w);
    t.total.backward();
    benchmark::DoNotOptimize(t.total.item());
  }
  const double cpu = bench::process_cpu_seconds() - c0;
  state.counters["cpu_est_ms"] = cpu * 1e3 / state.iterations() / num_threads();
}
BENCHMARK(BM_LossesFwdBwd)
    ->Args({12800, 500})
    ->Args({2048, 200})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->MinTime(2.0);

// One term forward + backward at the paper preset. Arg: 0 focal, 1 keypoint L1, 2 geometry, 3 translation,
// 4 rotation (12 objects, 500 points, 2 of them ADD-S).
void BM_LossTerm(benchmark::State& state) {
  const int64_t B = 4, C = 22, K = 8, N = 12800, P = 500, O = 12;
  Generator g(3);
  auto leaf = [](Tensor t) {
    t.set_requires_grad(true);
    return t;
  };
  std::vector<int64_t> lab(B * N);
  for (auto& l : lab) l = static_cast<int64_t>(g.randint(4));
  const Tensor labels = from_vector<int64_t>(lab, {B, N});
  const Tensor logits = leaf(randn({B, C, N}, g));
  const Tensor kp = leaf(randn({B, K, N, 3}, g)), kpt = randn({B, K, N, 3}, g);
  const Tensor t = leaf(randn({B, N, 3}, g)), tt = randn({B, N, 3}, g);
  const Tensor R = leaf(randn({O, 3, 3}, g)), Rg = randn({O, 3, 3}, g), pts = randn({O, P, 3}, g, 0, 0.05);
  std::vector<bool> sym(O, false);
  sym[1] = sym[5] = true;
  const int which = static_cast<int>(state.range(0));
  const double c0 = bench::process_cpu_seconds();
  for (auto _ : state) {
    Tensor l;
    switch (which) {
      case 0: l = train::focal_loss(logits, labels); break;
      case 1: l = train::keypoint_offset_loss(kp, kpt, labels); break;
      case 2: l = train::keypoint_geometry_loss(kp, kpt, labels); break;
      case 3: l = train::translation_loss(t, tt, labels); break;
      default: l = train::rotation_loss(R, Rg, pts, sym); break;
    }
    l.backward();
    benchmark::DoNotOptimize(l.item());
  }
  const double cpu = bench::process_cpu_seconds() - c0;
  state.counters["cpu_est_ms"] = cpu * 1e3 / state.iterations() / num_threads();
}
BENCHMARK(BM_LossTerm)->DenseRange(0, 4)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();

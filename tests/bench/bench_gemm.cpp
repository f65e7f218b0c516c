// SGEMM throughput: GFLOP/s and % of the machine's peak for square sizes and the conv-shaped 64 x 76800 x
// 576, per ISA. pct_peak is against 455 GFLOP/s (the issues' figure for two AVX-512 cores); override with
// KG_PEAK_GFLOPS, e.g. with the GFLOP/s of bm_fma_peak, which measures this machine's register-only FMA rate.
//   kg_bench_gemm [--benchmark_filter=...]   (threads: OMP_NUM_THREADS, default all cores)
#include <benchmark/benchmark.h>
#include <immintrin.h>
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

#include "bench_cpu_time.h"
#include "core/allocator.h"
#include "core/kernels/gemm.h"
#include "core/kernels/kernels.h"
#include "core/kernels/tuning.h"
#include "core/parallel.h"
#include "gemm_candidates.h"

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

std::vector<float> random_vec(int64_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> d(-1.f, 1.f);
  std::vector<float> v(static_cast<size_t>(n));
  for (auto& x : v) x = d(rng);
  return v;
}

// n floats in tensor storage (kg::allocate: 64-byte aligned, 2 MiB aligned with huge pages from 2 MiB), as
// the operands of kgpose's own GEMMs are; or, with `plain`, in a std::vector (16-byte aligned here).
class Operand {
 public:
  Operand(int64_t n, unsigned seed, bool plain) : bytes_(sizeof(float) * static_cast<size_t>(n)) {
    const std::vector<float> v = seed ? random_vec(n, seed) : std::vector<float>(static_cast<size_t>(n), 0.f);
    if (plain) {
      vec_ = v;
      p_ = vec_.data();
    } else {
      p_ = static_cast<float*>(kg::allocate(bytes_));
      std::copy(v.begin(), v.end(), p_);
    }
  }
  ~Operand() {
    if (vec_.empty()) kg::deallocate(p_, bytes_);
  }
  Operand(const Operand&) = delete;
  Operand& operator=(const Operand&) = delete;
  float* data() const { return p_; }

 private:
  size_t bytes_;
  std::vector<float> vec_;
  float* p_ = nullptr;
};

// Operands in tensor storage unless `plain` (std::vector, as this benchmark had them until 2026-12-21).
void bm_sgemm(benchmark::State& state, kg::Isa isa, bool ta, bool tb, bool plain = false) {
  if (!kg::isa_supported(isa)) {
    state.SkipWithError("ISA not supported");
    return;
  }
  const int64_t M = state.range(0), N = state.range(1), K = state.range(2);
  const Operand a(M * K, 1, plain), b(K * N, 2, plain), c(M * N, 0, plain);
  const auto& t = kg::kernels_for(isa);
  const int64_t lda = ta ? M : K, ldb = tb ? K : N;
  t.sgemm(ta, tb, M, N, K, 1.f, a.data(), lda, b.data(), ldb, 0.f, c.data(), N);  // warm workspaces
  const double cpu0 = kg::bench::process_cpu_seconds();
  double min_thread = 1e30, min_wall = 1e30;
  for (auto _ : state) {
    const double t0 = thread_cpu_seconds();
    const auto w0 = std::chrono::steady_clock::now();
    t.sgemm(ta, tb, M, N, K, 1.f, a.data(), lda, b.data(), ldb, 0.f, c.data(), N);
    benchmark::ClobberMemory();
    min_wall =
        std::min(min_wall, std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count());
    min_thread = std::min(min_thread, thread_cpu_seconds() - t0);
  }
  const double cpu = kg::bench::process_cpu_seconds() - cpu0;
  const double flops = 2.0 * M * N * K;
  // Best single call: flops per CPU-second of the calling thread (= the whole call with one thread), and
  // wall.
  state.counters["min_thread_GFLOP/s"] = flops / 1e9 / min_thread;
  state.counters["best_wall_GFLOP/s"] = flops / 1e9 / min_wall;
  // Uncontended estimate: flops per process CPU-second times the thread count used.
  const int used = M * N * K >= 64 * 64 * 64 ? kg::num_threads() : 1;
  state.counters["cpu_est_GFLOP/s"] = flops * state.iterations() / 1e9 / cpu * used;
  state.counters["GFLOP/s"] =
      benchmark::Counter(flops * state.iterations() / 1e9, benchmark::Counter::kIsRate);
  state.counters["pct_peak"] = benchmark::Counter(flops * state.iterations() / 1e9 / peak_gflops() * 100.0,
                                                  benchmark::Counter::kIsRate);
  state.counters["threads"] = kg::num_threads();
  state.SetLabel(std::string(kg::isa_name(isa)) + " peak " + std::to_string(static_cast<int>(peak_gflops())));
}

void shapes(benchmark::internal::Benchmark* b) {
  b->Args({256, 256, 256})->Args({1024, 1024, 1024})->Args({2048, 2048, 2048})->Args({64, 76800, 576});
  b->Unit(benchmark::kMillisecond)->UseRealTime();
}

// The micro-kernel alone on L1/L2-resident packed panels: the ceiling the blocked driver can reach (1
// thread).
void bm_ukernel(benchmark::State& state, kg::Isa isa) {
  if (!kg::isa_supported(isa)) {
    state.SkipWithError("ISA not supported");
    return;
  }
  kg::kernels_detail::GemmUkernel uk = kg::kernels_detail::gemm_ukernel(isa);
  if (state.range(2) > 0 &&
      !kg::kernels_detail::gemm_ukernel_candidate_avx512(static_cast<int>(state.range(2)), uk)) {
    state.SkipWithError("no such candidate");
    return;
  }
  const int64_t kc = state.range(0), panels = state.range(1);
  auto a = random_vec(uk.mr * kc, 1), b = random_vec(uk.nr * kc * panels, 2);
  std::vector<float> c(static_cast<size_t>(uk.mr * uk.nr * panels));
  // std::vector data is 16-byte aligned only; copy into 64-byte aligned buffers as the driver's workspace is.
  float* ap = static_cast<float*>(std::aligned_alloc(64, a.size() * 4 + 64));
  float* bp = static_cast<float*>(std::aligned_alloc(64, b.size() * 4 + 64));
  std::copy(a.begin(), a.end(), ap);
  std::copy(b.begin(), b.end(), bp);
  double min_thread = 1e30;
  for (auto _ : state) {
    const double t0 = thread_cpu_seconds();
    for (int rep = 0; rep < 16; ++rep)
      for (int64_t r = 0; r < panels; ++r)
        uk.fn(kc, ap, bp + r * uk.nr * kc, c.data() + r * uk.nr, uk.nr * panels, 1.f, 1.f);
    benchmark::ClobberMemory();
    min_thread = std::min(min_thread, thread_cpu_seconds() - t0);
  }
  const double flops = 16 * 2.0 * uk.mr * uk.nr * kc * panels;
  state.counters["min_thread_GFLOP/s"] = flops / 1e9 / min_thread;
  state.counters["GFLOP/s"] =
      benchmark::Counter(flops * state.iterations() / 1e9, benchmark::Counter::kIsRate);
  state.SetLabel(std::string(kg::isa_name(isa)) + " " + std::to_string(uk.mr) + "x" + std::to_string(uk.nr));
  std::free(ap);
  std::free(bp);
}

// SGEMM 1024^3 (AVX-512) under other cache blocking: args mc, kc, nc. Restores the default afterwards.
void bm_blocking(benchmark::State& state) {
  if (!kg::isa_supported(kg::Isa::avx512)) {
    state.SkipWithError("ISA not supported");
    return;
  }
  kg::kernels_detail::GemmUkernel& table_uk = kg::kernels_detail::mutable_gemm_ukernel(kg::Isa::avx512);
  const kg::kernels_detail::GemmUkernel saved = table_uk;
  kg::kernels_detail::gemm_ukernel_candidate_avx512(static_cast<int>(state.range(6)), table_uk);
  const auto& cand = table_uk;
  // mc and nc are given in tiles of the candidate.
  kg::kernels_detail::set_gemm_blocking(kg::Isa::avx512, state.range(0) * cand.mr, state.range(1),
                                        state.range(2) * cand.nr);
  state.SetLabel(std::to_string(cand.mr) + "x" + std::to_string(cand.nr));
  const int64_t M = state.range(3), N = state.range(4), K = state.range(5);
  auto a = random_vec(M * K, 1), b = random_vec(K * N, 2);
  std::vector<float> c(static_cast<size_t>(M * N), 0.f);
  const auto& t = kg::kernels_for(kg::Isa::avx512);
  t.sgemm(false, false, M, N, K, 1.f, a.data(), K, b.data(), N, 0.f, c.data(), N);
  const double cpu0 = kg::bench::process_cpu_seconds();
  for (auto _ : state) {
    t.sgemm(false, false, M, N, K, 1.f, a.data(), K, b.data(), N, 0.f, c.data(), N);
    benchmark::ClobberMemory();
  }
  const double cpu = kg::bench::process_cpu_seconds() - cpu0;
  const double flops = 2.0 * M * N * K;
  state.counters["GFLOP/s"] =
      benchmark::Counter(flops * state.iterations() / 1e9, benchmark::Counter::kIsRate);
  state.counters["cpu_est_GFLOP/s"] =
      flops * state.iterations() / 1e9 / cpu * (M * N * K >= 64 * 64 * 64 ? kg::num_threads() : 1);
  table_uk = saved;  // the kernel table's tile and blocking again
}

// Packing alone: all of a K x N row-major B (trans = false) or its transpose, in (kc x nc) blocks, as the
// driver does; reports packed elements per CPU nanosecond. Args: K, N, trans.
void bm_pack_b(benchmark::State& state) {
  const auto& uk = kg::kernels_detail::gemm_ukernel(kg::detected_isa());
  const int64_t K = state.range(0), N = state.range(1);
  const bool trans = state.range(2) != 0;
  auto b = random_vec(K * N, 1);
  float* dst = static_cast<float*>(std::aligned_alloc(64, sizeof(float) * uk.kc * uk.nc));
  const double cpu0 = kg::bench::process_cpu_seconds();
  for (auto _ : state) {
    for (int64_t jc = 0; jc < N; jc += uk.nc)
      for (int64_t pc = 0; pc < K; pc += uk.kc)
        uk.pack_b(dst, b.data(), trans ? K : N, trans, pc, std::min(uk.kc, K - pc), jc,
                  std::min(uk.nc, N - jc), uk.nr);
    benchmark::ClobberMemory();
  }
  const double cpu = kg::bench::process_cpu_seconds() - cpu0;
  state.counters["elems_per_ns"] = K * N * state.iterations() / cpu / 1e9;
  std::free(dst);
}

}  // namespace

BENCHMARK(bm_pack_b)
    ->Args({576, 76800, 0})
    ->Args({576, 4096, 0})
    ->Args({1024, 1024, 1})
    ->Args({1024, 1024, 0})
    ->Unit(benchmark::kMillisecond);

// Args: mc (in MR tiles), kc, nc (in NR tiles), then M, N, K, then the AVX-512 micro-kernel candidate.
// Rates are per CPU second of the (single) benchmark thread unless threads are used.
BENCHMARK(bm_blocking)
    ->ArgsProduct({{24}, {256, 384, 512}, {20, 64}, {1024}, {1024}, {1024}, {0}})
    ->ArgsProduct({{6, 12, 48}, {384, 512}, {20}, {1024}, {1024}, {1024}, {0}})
    ->ArgsProduct({{24}, {384}, {20}, {1024}, {1024}, {1024}, {1, 2, 3, 7}})
    ->ArgsProduct({{24}, {384}, {20}, {2048}, {2048}, {2048}, {0, 7}})
    ->ArgsProduct({{24}, {288, 384, 577}, {10, 20, 40}, {64}, {76800}, {576}, {0, 2}})
    ->ArgsProduct({{24}, {384}, {20}, {64, 128, 256}, {4096, 76800}, {576}, {0, 2}})
    ->Unit(benchmark::kMillisecond);

// C = A * B^T with a small C over a long depth: the weight gradients gy * x^T of KGpose's narrow point and
// attention layers (shapes seen in the small preset's training step). Args: M, N, K, dot path on (1) / off
// (0).
void bm_sgemm_small_c(benchmark::State& state) {
  if (!kg::isa_supported(kg::Isa::avx512)) {
    state.SkipWithError("needs AVX-512");
    return;
  }
  const int64_t M = state.range(0), N = state.range(1), K = state.range(2);
  kg::kernels_detail::kernel_tuning().gemm_dot = state.range(3) != 0;
  auto a = random_vec(M * K, 1), b = random_vec(N * K, 2);
  std::vector<float> c(static_cast<size_t>(M * N), 0.f);
  const auto& t = kg::kernels_for(kg::Isa::avx512);
  t.sgemm(false, true, M, N, K, 1.f, a.data(), K, b.data(), K, 0.f, c.data(), N);
  double min_wall = 1e30;
  for (auto _ : state) {
    const auto w0 = std::chrono::steady_clock::now();
    t.sgemm(false, true, M, N, K, 1.f, a.data(), K, b.data(), K, 0.f, c.data(), N);
    benchmark::ClobberMemory();
    min_wall =
        std::min(min_wall, std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count());
  }
  kg::kernels_detail::kernel_tuning().gemm_dot = true;
  state.counters["best_wall_GFLOP/s"] = 2.0 * M * N * K / 1e9 / min_wall;
  state.counters["threads"] = kg::num_threads();
}
BENCHMARK(bm_sgemm_small_c)
    ->ArgsProduct({{4}, {4, 10}, {32768}, {0, 1}})
    ->ArgsProduct({{8}, {8}, {32768}, {0, 1}})
    ->ArgsProduct({{16}, {16}, {4800, 8192, 19200}, {0, 1}})
    ->ArgsProduct({{16}, {32}, {2048, 4800}, {0, 1}})
    ->ArgsProduct({{32}, {32}, {1024, 2048}, {0, 1}})
    ->ArgsProduct({{16}, {144}, {1200, 19200}, {0, 1}})
    ->ArgsProduct({{16}, {576}, {4800}, {0, 1}})
    ->ArgsProduct({{64}, {64}, {2048, 8192}, {0, 1}})
    ->Unit(benchmark::kMicrosecond)
    ->UseRealTime();

// The machine's f32 FMA peak, measured: each thread runs 12 independent chains of register-only AVX-512 FMAs
// (no loads, enough chains to cover the FMA latency on two ports), all threads in one parallel region. This
// is the ceiling every GFLOP/s figure here is bounded by (the issues' 455 GFLOP/s is a nominal figure; this
// VM measured 407-423 at quiet moments). Reports the rate of all threads together (wall) and the best
// thread's (CPU time). GCC 12 warns about the deliberately undefined source vectors inside its own AVX-512
// intrinsics.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
__attribute__((target("avx512f"))) float fma_chains(int64_t iters) {
  __m512 acc[12];
  for (int i = 0; i < 12; ++i) acc[i] = _mm512_set1_ps(static_cast<float>(i));
  const __m512 m = _mm512_set1_ps(1.0000001f), c = _mm512_set1_ps(1e-7f);
  for (int64_t it = 0; it < iters; ++it) {
#pragma GCC unroll 12
    for (int i = 0; i < 12; ++i) acc[i] = _mm512_fmadd_ps(acc[i], m, c);
  }
  __m512 s = acc[0];
  for (int i = 1; i < 12; ++i) s = _mm512_add_ps(s, acc[i]);
  return _mm512_reduce_add_ps(s);
}
#pragma GCC diagnostic pop

void bm_fma_peak(benchmark::State& state) {
  if (!kg::isa_supported(kg::Isa::avx512)) {
    state.SkipWithError("needs AVX-512");
    return;
  }
  const int64_t iters = 20'000'000;  // 3.84 GFLOP a thread, ~25 ms at 150 GFLOP/s
  const int threads = kg::num_threads();
  double best_thread_rate = 0, sink = 0;
  for (auto _ : state) {
    std::vector<double> rate(static_cast<size_t>(threads), 0.0);
    std::vector<float> out(static_cast<size_t>(threads), 0.f);
#pragma omp parallel num_threads(threads)
    {
      const int t = omp_get_thread_num();
      const double t0 = thread_cpu_seconds();
      out[static_cast<size_t>(t)] = fma_chains(iters);
      rate[static_cast<size_t>(t)] = 2.0 * 12 * 16 * iters / 1e9 / (thread_cpu_seconds() - t0);
    }
    for (int t = 0; t < threads; ++t) {
      best_thread_rate = std::max(best_thread_rate, rate[static_cast<size_t>(t)]);
      sink += out[static_cast<size_t>(t)];
    }
  }
  benchmark::DoNotOptimize(sink);
  const double flops = 2.0 * 12 * 16 * iters * threads;
  state.counters["GFLOP/s"] =
      benchmark::Counter(flops * state.iterations() / 1e9, benchmark::Counter::kIsRate);
  state.counters["best_thread_GFLOP/s"] = best_thread_rate;
  state.counters["threads"] = threads;
}
BENCHMARK(bm_fma_peak)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(1.0);

// Args: kc, number of B panels (1: all in L1; 8: B streams from L2), AVX-512 candidate index (0 = default).
BENCHMARK_CAPTURE(bm_ukernel, avx512, kg::Isa::avx512)
    ->ArgsProduct({{384}, {1, 8}, {0, 1, 2, 3, 4, 5, 6, 7}})
    ->UseRealTime();
BENCHMARK_CAPTURE(bm_ukernel, avx2, kg::Isa::avx2)->Args({256, 8, 0})->UseRealTime();
BENCHMARK_CAPTURE(bm_sgemm, avx512_nn, kg::Isa::avx512, false, false)->Apply(shapes);
BENCHMARK_CAPTURE(bm_sgemm, avx512_nn_plain, kg::Isa::avx512, false, false, true)
    ->Args({1024, 1024, 1024})
    ->Args({2048, 2048, 2048})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(bm_sgemm, avx512_tn, kg::Isa::avx512, true, false)->Apply(shapes);
BENCHMARK_CAPTURE(bm_sgemm, avx512_nt, kg::Isa::avx512, false, true)->Apply(shapes);
BENCHMARK_CAPTURE(bm_sgemm, avx2_nn, kg::Isa::avx2, false, false)->Apply(shapes);
BENCHMARK_CAPTURE(bm_sgemm, scalar_nn, kg::Isa::scalar, false, false)
    ->Args({256, 256, 256})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

BENCHMARK_MAIN();

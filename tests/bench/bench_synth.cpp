// Synthetic data generation speed: runs the real kgpose_synth program (next to this binary) and reports
// frames per second at 640×480 on 2 threads. The per-frame rate is the marginal one (two runs that differ
// only in the number of frames), so the fixed cost of building models and SIFT keypoints is excluded; the
// DefaultDemoDataset benchmark times the whole demo dataset (8 sequences × 20 frames) including that cost.
#include <benchmark/benchmark.h>

#include <sys/resource.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <string>

namespace {

namespace fs = std::filesystem;

fs::path bin_dir() { return fs::read_symlink("/proc/self/exe").parent_path(); }

double children_cpu_seconds() {
  rusage u{};
  getrusage(RUSAGE_CHILDREN, &u);
  return u.ru_utime.tv_sec + u.ru_stime.tv_sec + 1e-6 * (u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

/// Wall seconds of one kgpose_synth run (-1 on failure); *cpu receives its CPU seconds (all threads).
double run_synth(const std::string& args, double* cpu = nullptr) {
  const fs::path out = fs::temp_directory_path() / ("kg_bench_synth_" + std::to_string(::getpid()));
  fs::remove_all(out);
  const std::string cmd =
      (bin_dir() / "kgpose_synth").string() + " --out " + out.string() + " --threads 2 --quiet " + args;
  const double c0 = children_cpu_seconds();
  const auto t0 = std::chrono::steady_clock::now();
  const int rc = std::system(cmd.c_str());
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (cpu) *cpu = children_cpu_seconds() - c0;
  fs::remove_all(out);
  if (rc != 0) return -1;
  return s;
}

void BM_SynthFramesPerSecond640x480(benchmark::State& state) {
  for (auto _ : state) {
    double cpu_small = 0, cpu_large = 0;
    const double small = run_synth("--sequences 2 --frames 2 --seed 1", &cpu_small);
    const double large = run_synth("--sequences 2 --frames 22 --seed 1", &cpu_large);
    if (small < 0 || large < 0) {
      state.SkipWithError("kgpose_synth failed");
      return;
    }
    state.SetIterationTime(large - small);
    state.counters["frames_per_s"] = 40.0 / (large - small);
    state.counters["fixed_cost_s"] = small - 4.0 * (large - small) / 40.0;
    // CPU seconds per frame (both threads): independent of other load on the machine.
    state.counters["cpu_s_per_frame"] = (cpu_large - cpu_small) / 40.0;
  }
}
BENCHMARK(BM_SynthFramesPerSecond640x480)->UseManualTime()->Iterations(1)->Unit(benchmark::kSecond);

void BM_DefaultDemoDataset(benchmark::State& state) {
  for (auto _ : state) {
    double cpu = 0;
    const double s = run_synth("--sequences 8 --frames 20 --seed 0", &cpu);
    if (s < 0) {
      state.SkipWithError("kgpose_synth failed");
      return;
    }
    state.SetIterationTime(s);
    state.counters["frames_per_s_incl_setup"] = 160.0 / s;
    state.counters["cpu_s"] = cpu;
  }
}
BENCHMARK(BM_DefaultDemoDataset)->UseManualTime()->Iterations(1)->Unit(benchmark::kSecond);

}  // namespace

BENCHMARK_MAIN();

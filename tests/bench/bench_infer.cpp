// Inference latency of one RGB-D frame (kgpose_infer's chain: preprocess -> KGposeNet::forward -> selection)
// at the small preset (KGposeConfig::small(): 120x160, 2,048 points) and the paper preset (480x640, 12,800
// points), random weights (latency does not depend on them). Frames come from kg_synth, rendered once at each
// size. Counters: per-stage wall time (mean and minimum over the iterations) and process CPU seconds per
// frame.
//   kg_bench_infer [--benchmark_filter=small|paper]
#include <benchmark/benchmark.h>

#include <algorithm>
#include <filesystem>
#include <map>
#include <memory>

#include <unistd.h>

#include "bench_cpu_time.h"
#include "core/parallel.h"
#include "core/random.h"
#include "data/synth/dataset_writer.h"
#include "data/ycb_meta.h"
#include "data/ycb_split.h"
#include "eval/infer_runner.h"
#include "nn/kgpose/kgpose_net.h"

using namespace kg;
using namespace kg::eval;
namespace fs = std::filesystem;

namespace {

struct Setup {
  std::shared_ptr<nn::kgpose::KGposeNet> net;
  RgbdImages images;
  Eigen::Matrix3d K;
  double depth_scale = 10000;
  data::DatasetOptions opt;
};

// One synthetic frame of width x height (4 objects) and a random-weight network of cfg, made once per preset.
const Setup& setup(bool paper) {
  static std::map<bool, std::unique_ptr<Setup>> cache;
  auto& slot = cache[paper];
  if (slot) return *slot;
  auto s = std::make_unique<Setup>();
  const nn::kgpose::KGposeConfig cfg =
      paper ? nn::kgpose::KGposeConfig::paper() : nn::kgpose::KGposeConfig::small();
  const fs::path root = fs::temp_directory_path() /
                        ("kg_bench_infer_" + std::to_string(::getpid()) + (paper ? "_paper" : "_small"));
  data::synth::SynthOptions so;
  so.out = root;
  so.sequences = 1;
  so.frames = 1;
  so.seed = 3;
  so.width = static_cast<int>(cfg.image_width);
  so.height = static_cast<int>(cfg.image_height);
  so.classes = {2, 5, 13, 19};
  so.objects_per_frame = 4;
  so.test_sequences = 0;
  data::synth::generate_dataset(so);
  const data::FrameId id{0, 1};
  const data::FramePaths paths = data::frame_paths(root, id);
  s->images = read_rgbd_images(paths.color, paths.depth);
  const data::YcbMeta meta = data::read_ycb_meta(paths.meta);
  s->K = meta.K;
  s->depth_scale = meta.factor_depth;
  fs::remove_all(root);

  Generator gen(1);
  s->net = std::make_shared<nn::kgpose::KGposeNet>(cfg, gen);
  s->net->set_model_keypoints(randn({cfg.num_classes, cfg.num_keypoints, 3}, gen, 0.0, 0.05));
  s->net->eval();
  s->opt.num_points = cfg.num_points;
  s->opt.input_scale = 1.0;
  s->opt.neighbours.k = static_cast<int>(cfg.randla.k_n);
  s->opt.neighbours.sub_ratio = static_cast<int>(cfg.randla.sub_sampling_ratio.at(0));
  s->opt.neighbours.threads = num_threads();
  slot = std::move(s);
  return *slot;
}

void BM_InferFrame(benchmark::State& state, bool paper) {
  const Setup& s = setup(paper);
  double pre = 0, net = 0, sel = 0, cpu = 0;
  double pre_min = 1e30, net_min = 1e30, sel_min = 1e30;
  int64_t n = 0;
  for (auto _ : state) {
    const double c0 = bench::process_cpu_seconds();
    const InferResult r =
        infer_frame(*s.net, s.images, s.K, s.depth_scale, s.opt, {}, static_cast<uint64_t>(n));
    cpu += bench::process_cpu_seconds() - c0;
    benchmark::DoNotOptimize(r.detections.data());
    pre += r.times.preprocess, net += r.times.network, sel += r.times.selection;
    pre_min = std::min(pre_min, r.times.preprocess);
    net_min = std::min(net_min, r.times.network);
    sel_min = std::min(sel_min, r.times.selection);
    ++n;
  }
  const double d = static_cast<double>(std::max<int64_t>(n, 1));
  state.counters["preprocess_s"] = pre / d;
  state.counters["network_s"] = net / d;
  state.counters["selection_s"] = sel / d;
  state.counters["preprocess_min_s"] = pre_min;
  state.counters["network_min_s"] = net_min;
  state.counters["selection_min_s"] = sel_min;
  state.counters["cpu_s_per_frame"] = cpu / d;
  state.counters["threads"] = num_threads();
}

BENCHMARK_CAPTURE(BM_InferFrame, small, false)->Unit(benchmark::kMillisecond)->Iterations(10)->UseRealTime();
BENCHMARK_CAPTURE(BM_InferFrame, paper, true)->Unit(benchmark::kMillisecond)->Iterations(3)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();

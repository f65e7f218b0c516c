// Metric cost at the YCB-Video test scale: ADD + ADD-S for 2,949 keyframes × 5 objects (~2.6k model points).
#include <benchmark/benchmark.h>

#include <cmath>
#include <filesystem>

#include <unistd.h>

#include <Eigen/Geometry>

#include "core/parallel.h"
#include "core/random.h"
#include "data/object_models.h"
#include "data/ycb_classes.h"
#include "data/ycb_meta.h"
#include "data/ycb_split.h"
#include "eval/bop_predictions.h"
#include "eval/scoring.h"

using namespace kg::eval;

namespace {

constexpr int kFrames = 2949;
constexpr int kObjectsPerFrame = 5;
constexpr int kModelPoints = 2620;

// Points on the surface of a box of a few cm, like points.xyz of a YCB object.
ModelCloud box_surface(kg::Generator& g, double sx, double sy, double sz) {
  ModelCloud m(kModelPoints, 3);
  for (int i = 0; i < kModelPoints; ++i) {
    Eigen::Vector3d p(sx * (g.uniform() - 0.5), sy * (g.uniform() - 0.5), sz * (g.uniform() - 0.5));
    const int face = static_cast<int>(g.randint(3));
    p(face) = (g.uniform() < 0.5 ? -0.5 : 0.5) * (face == 0 ? sx : face == 1 ? sy : sz);
    m.row(i) = p.transpose();
  }
  return m;
}

Eigen::Matrix3d random_rotation(kg::Generator& g, double max_angle) {
  const Eigen::Vector3d axis(g.normal(), g.normal(), g.normal());
  return Eigen::AngleAxisd(max_angle * g.uniform(), axis.normalized()).toRotationMatrix();
}

struct Problem {
  ModelSet models;
  std::vector<FrameGt> gt;
  std::vector<std::vector<PosePrediction>> preds;
};

// error_scale: 1 = good predictions (~1 cm, ~5°), 10 = poor ones (~10 cm, ~50°; the k-d tree works harder).
Problem make_problem(double error_scale) {
  kg::Generator g(1234);
  Problem p;
  for (int c = 1; c <= 21; ++c) {
    p.models.emplace(c, ModelPoints(box_surface(g, 0.05 + 0.01 * (c % 7), 0.08 + 0.01 * (c % 5), 0.12)));
  }
  p.gt.resize(kFrames);
  p.preds.resize(kFrames);
  for (int f = 0; f < kFrames; ++f) {
    for (int k = 0; k < kObjectsPerFrame; ++k) {
      GtObject o;
      o.class_id = 1 + (f * 7 + k * 3) % 21;
      o.pose.R = random_rotation(g, M_PI);
      o.pose.t =
          Eigen::Vector3d(0.3 * (g.uniform() - 0.5), 0.2 * (g.uniform() - 0.5), 0.7 + 0.4 * g.uniform());
      p.gt[static_cast<size_t>(f)].objects.push_back(o);
      PosePrediction pr;
      pr.class_id = o.class_id;
      pr.pose.R = o.pose.R * random_rotation(g, error_scale * 5.0 * M_PI / 180.0);
      pr.pose.t = o.pose.t +
                  error_scale * 0.01 * Eigen::Vector3d(g.normal(), g.normal(), g.normal()) / std::sqrt(3.0);
      p.preds[static_cast<size_t>(f)].push_back(pr);
    }
  }
  return p;
}

void BM_ScoreKeyframes(benchmark::State& state) {
  const Problem p = make_problem(static_cast<double>(state.range(0)));
  kg::set_num_threads(static_cast<int>(state.range(1)));
  for (auto _ : state) {
    auto scores = score_frames(p.gt, p.preds, p.models);
    benchmark::DoNotOptimize(scores.data());
  }
  state.counters["instances"] = kFrames * kObjectsPerFrame;
  state.counters["threads"] = static_cast<double>(state.range(1));
}
BENCHMARK(BM_ScoreKeyframes)
    ->ArgNames({"err", "thr"})
    ->Args({1, 1})
    ->Args({1, 2})
    ->Args({10, 2})
    ->Unit(benchmark::kMillisecond)
    ->Iterations(2)
    ->UseRealTime();

void BM_BuildTree(benchmark::State& state) {
  kg::Generator g(7);
  const ModelCloud m = box_surface(g, 0.06, 0.09, 0.12);
  for (auto _ : state) {
    ModelPoints mp(m);
    benchmark::DoNotOptimize(mp.size());
  }
}
BENCHMARK(BM_BuildTree)->Unit(benchmark::kMicrosecond);

// Reading the ground truth of 2,949 frames (meta.mat via matio) and a 14,745-row BOP CSV (strict checks), as
// kgpose_eval does before scoring. The synthetic root is written once, in a temp folder.
void BM_LoadGtAndCsv(benchmark::State& state) {
  namespace fs = std::filesystem;
  const fs::path root = fs::temp_directory_path() / ("kg_bench_eval_" + std::to_string(::getpid()));
  const Problem p = make_problem(1.0);
  std::vector<kg::data::FrameId> ids;
  std::vector<BopEstimate> rows;
  for (int f = 0; f < kFrames; ++f) {
    const kg::data::FrameId id{48 + f / 250, 1 + f % 250};
    kg::data::YcbMeta meta;
    for (const GtObject& o : p.gt[static_cast<size_t>(f)].objects) {
      meta.cls_indexes.push_back(o.class_id);
      kg::data::Pose34 rt;
      rt << o.pose.R, o.pose.t;
      meta.poses.push_back(rt);
    }
    meta.K = kg::data::ycb_default_intrinsics(id.sequence);
    const fs::path path = kg::data::frame_paths(root, id).meta;
    fs::create_directories(path.parent_path());
    kg::data::write_ycb_meta(path, meta);
    ids.push_back(id);
    for (const PosePrediction& pr : p.preds[static_cast<size_t>(f)]) {
      BopEstimate e;
      e.scene_id = id.sequence;
      e.im_id = id.frame;
      e.obj_id = pr.class_id;
      e.R = pr.pose.R;
      e.t_mm = pr.pose.t * 1000.0;
      e.time = 0.25;
      rows.push_back(e);
    }
  }
  fs::create_directories(root / "image_sets");
  kg::data::write_split_list(root / "image_sets" / "keyframe.txt", ids, false);
  write_bop_csv(root / "preds.csv", rows);
  for (auto _ : state) {
    const DatasetGt gt = load_dataset_gt(root, "keyframe");
    const auto back = read_bop_csv(root / "preds.csv", read_options(gt, "keyframe"));
    const GroupedPredictions grouped = group_predictions(back, gt);
    benchmark::DoNotOptimize(grouped.per_frame.data());
  }
  state.counters["frames"] = kFrames;
  state.counters["rows"] = static_cast<double>(rows.size());
  fs::remove_all(root);
}
BENCHMARK(BM_LoadGtAndCsv)->Unit(benchmark::kMillisecond)->Iterations(2)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();

// kgpose_eval: scores BOP-format pose predictions (or the ground truth itself, --gt) against a YCB-Video-layout
// root with the YCB-Video protocol (ADD-S / ADD(S) AUC, ADD-S < 2 cm) and writes the paper's table, JSON, CSV,
// curves and overlays. Evaluating a checkpoint (--config/--checkpoint) needs the network, not in this build yet.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <string>

#include <unistd.h>

#include <CLI/CLI.hpp>

#include "core/check.h"
#include "core/parallel.h"
#include "data/image_io.h"
#include "eval/bop_predictions.h"
#include "eval/overlay.h"
#include "eval/report.h"

namespace fs = std::filesystem;
using namespace kg;
using namespace kg::eval;

namespace {

struct Args {
  std::string predictions, dataset, split = "keyframe", out, csv, curves, overlays, symmetric = "ycb";
  std::string config, checkpoint;
  bool gt = false;
  int threads = 0;
  int overlay_limit = 0;
};

class Stopwatch {
 public:
  double lap() {
    const auto now = std::chrono::steady_clock::now();
    const double s = std::chrono::duration<double>(now - last_).count();
    last_ = now;
    return s;
  }

 private:
  std::chrono::steady_clock::time_point last_ = std::chrono::steady_clock::now();
};

void say(const std::string& msg) { std::cerr << "kgpose_eval: " << msg << "\n"; }

std::string seconds(double s) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.2f s", s);
  return buf;
}

void write_overlays(const Args& a, const DatasetGt& gt, const GroupedPredictions& grouped, const ModelSet& models) {
  const fs::path dir = a.overlays;
  fs::create_directories(dir);
  int written = 0;
  for (size_t i = 0; i < gt.frames.size(); ++i) {
    if (grouped.per_frame[i].empty()) continue;
    if (a.overlay_limit > 0 && written >= a.overlay_limit) break;
    const data::FrameId& id = gt.frames[i];
    const cv::Mat rgb = data::read_color_png(data::frame_paths(gt.root, id).color);
    const cv::Mat img = draw_pose_overlay(rgb, gt.K[i], grouped.per_frame[i], models);
    char name[64];
    std::snprintf(name, sizeof(name), "%04d_%06d.png", id.sequence, id.frame);
    data::write_color_png(dir / name, img);
    ++written;
  }
  say("wrote " + std::to_string(written) + " overlay images to " + dir.string());
}

int run(const Args& a) {
  if (!a.config.empty() || !a.checkpoint.empty()) {
    say("error: model evaluation (--config/--checkpoint) is not available in this build yet: the KGpose network "
        "and its inference runner are not implemented. Score existing predictions with --predictions FILE.csv "
        "--dataset ROOT, or check the scoring path with --gt --dataset ROOT.");
    return 2;
  }
  KG_CHECK(a.gt != !a.predictions.empty(), "give exactly one of --predictions FILE.csv or --gt");
  KG_CHECK(!a.dataset.empty(), "--dataset ROOT is required");
  if (a.threads > 0) set_num_threads(a.threads);
  const SymmetricSet sym = parse_symmetric_set(a.symmetric);
  Stopwatch clock, total;

  // A progress line that rewrites itself on a terminal; logs (not a TTY) get only the summary line below.
  const bool tty = ::isatty(2) != 0;
  const DatasetGt gt = load_dataset_gt(a.dataset, a.split, [tty](size_t done, size_t n) {
    if (tty) std::cerr << "\rkgpose_eval: reading ground truth " << done << "/" << n << " frames" << std::flush;
  });
  if (tty) std::cerr << "\n";
  say("split '" + a.split + "' = " + gt.split_file.string() + ": " + std::to_string(gt.frames.size()) +
      " frames, read in " + seconds(clock.lap()));
  const std::vector<int> classes = gt_class_ids(gt);
  const ModelSet models = load_model_set(a.dataset, classes);
  say("model points of " + std::to_string(classes.size()) + " classes + k-d trees in " + seconds(clock.lap()));

  std::vector<BopEstimate> rows;
  const BopReadOptions opt = read_options(gt, a.split);
  if (a.gt) {
    // Through the whole path: GT → BOP CSV on disk → strict reader → scoring. Must give 100.
    const fs::path tmp = fs::temp_directory_path() / ("kgpose_eval_gt_" + std::to_string(::getpid()) + ".csv");
    write_bop_csv(tmp, gt_as_bop(gt));
    try {
      rows = read_bop_csv(tmp, opt);
    } catch (...) {
      fs::remove(tmp);
      throw;
    }
    fs::remove(tmp);
    say("--gt: ground truth written as BOP CSV and read back: " + std::to_string(rows.size()) + " rows");
  } else {
    rows = read_bop_csv(a.predictions, opt);
    say("read " + std::to_string(rows.size()) + " rows from " + a.predictions + " in " + seconds(clock.lap()));
  }
  const GroupedPredictions grouped = group_predictions(rows, gt);
  if (grouped.lower_score_dropped > 0) {
    say(std::to_string(grouped.lower_score_dropped) +
        " rows are extra estimates of an (image, object) already estimated; the highest score is kept");
  }
  if (grouped.not_in_gt > 0) {
    say(std::to_string(grouped.not_in_gt) +
        " estimates are of objects not in their image's ground truth; ignored (the protocol has no false-positive "
        "term)");
  }
  if (grouped.mean_time >= 0) {
    char buf[128];
    std::snprintf(buf, sizeof(buf), "method time per image (from the CSV): %.4f s over %lld images",
                  grouped.mean_time, static_cast<long long>(grouped.timed_images));
    say(buf);
  }

  clock.lap();
  const std::vector<InstanceScore> scores = score_frames(gt.gt, grouped.per_frame, models);
  const EvalSummary summary = summarize(scores, sym);
  say("scored " + std::to_string(scores.size()) + " instances (ADD, ADD-S) on " + std::to_string(num_threads()) +
      " threads in " + seconds(clock.lap()));
  std::cout << format_table(summary) << std::flush;

  if (!a.out.empty()) {
    write_json_report(a.out, summary);
    say("wrote " + a.out);
  }
  if (!a.csv.empty()) {
    write_csv_report(a.csv, summary);
    say("wrote " + a.csv);
  }
  if (!a.curves.empty()) {
    write_curves_png(a.curves, scores, sym);
    say("wrote " + a.curves);
  }
  if (!a.overlays.empty()) write_overlays(a, gt, grouped, models);
  say("total " + seconds(total.lap()));
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "kgpose_eval: YCB-Video pose evaluation (ADD-S / ADD(S) AUC up to 0.1 m, ADD-S < 2 cm) of BOP-format "
      "predictions against a YCB-Video-layout dataset root.\n"
      "  kgpose_eval --predictions FILE.csv --dataset ROOT [--split keyframe]\n"
      "  kgpose_eval --gt --dataset ROOT            (ground truth scored against itself: must print 100)\n"
      "BOP ids: scene_id = sequence (48 for data/0048), im_id = frame (1 for 000001), obj_id = class 1..21."};
  Args a;
  app.add_option("--predictions", a.predictions, "BOP results CSV: scene_id,im_id,obj_id,score,R,t,time (t in mm)");
  app.add_flag("--gt", a.gt, "score the ground truth against itself through the CSV path (sanity check)");
  app.add_option("--dataset", a.dataset, "YCB-Video root (data/, models/, image_sets/ or *_data_list.txt)");
  app.add_option("--split", a.split, "keyframe | test | NAME (image_sets/NAME.txt) | PATH to a list")
      ->capture_default_str();
  app.add_option("--out", a.out, "JSON report");
  app.add_option("--csv", a.csv, "CSV report");
  app.add_option("--curves", a.curves, "PNG of the accuracy-threshold curves (ALL)");
  app.add_option("--overlays", a.overlays, "folder for overlay PNGs of the predictions");
  app.add_option("--overlay-limit", a.overlay_limit, "at most this many overlay images (0 = all)")
      ->capture_default_str();
  app.add_option("--symmetric", a.symmetric, "symmetric set for ADD(S): ycb {13,16,19,20,21} | bop")
      ->capture_default_str();
  app.add_option("--threads", a.threads, "compute threads (0 = default)");
  app.add_option("--config", a.config, "model config (model evaluation: not available in this build yet)");
  app.add_option("--checkpoint", a.checkpoint, "checkpoint folder (model evaluation: not available yet)");
  CLI11_PARSE(app, argc, argv);
  try {
    return run(a);
  } catch (const std::exception& e) {
    std::cerr << "kgpose_eval: error: " << e.what() << "\n";
    return 1;
  }
}

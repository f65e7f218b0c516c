// kgpose_eval: scores a checkpoint on a split (--checkpoint), the untrained network of a config
// (--untrained), BOP-format pose predictions (--predictions) or the ground truth itself (--gt) against a
// YCB-Video-layout root with the YCB-Video protocol (ADD-S / ADD(S) AUC, ADD-S < 2 cm) and writes the paper's
// table, JSON, CSV, curves and overlays. A network's detections are written as a BOP results CSV first and
// scored from that file, through the same reader as --predictions, so the printed table is exactly what
// anyone scoring the CSV gets.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include <unistd.h>

#include <CLI/CLI.hpp>

#include "core/check.h"
#include "core/parallel.h"
#include "core/thread_limit.h"
#include "data/image_io.h"
#include "eval/bop_predictions.h"
#include "eval/model_predict.h"
#include "eval/overlay.h"
#include "eval/report.h"
#include "model/config.h"
#include "model/net_factory.h"
#include "model/precise_bn.h"

namespace fs = std::filesystem;
using namespace kg;
using namespace kg::eval;

namespace {

struct Args {
  std::string predictions, dataset, split = "keyframe", out, csv, curves, overlays, symmetric = "ycb";
  std::string config, checkpoint, save_predictions;
  std::vector<std::string> overrides;
  bool gt = false;
  bool untrained = false;  // score the network a training run of --config starts from
  bool split_given = false;
  bool from_network() const { return !checkpoint.empty() || untrained; }
  int threads = 0;
  int overlay_limit = 0;
  int64_t max_frames = 0;
  int64_t batch_size = 0;
  int64_t recalibrate_bn = 0;
  bool gt_segments = false;
  bool allow_empty =
      false;  // --predictions with no row: score it (every instance missed) instead of an error
};

// --out: a path ending in .json is the JSON report; anything else is a folder that receives report.json,
// report.csv, curves.png and (with --checkpoint or --untrained) predictions.csv. Explicit --csv / --curves /
// --save-predictions win over the folder's defaults.
void resolve_out(Args& a) {
  if (a.out.empty()) return;
  const fs::path out = a.out;
  if (out.extension() == ".json") return;
  fs::create_directories(out);
  a.out = (out / "report.json").string();
  if (a.csv.empty()) a.csv = (out / "report.csv").string();
  if (a.curves.empty()) a.curves = (out / "curves.png").string();
  if (a.save_predictions.empty()) a.save_predictions = (out / "predictions.csv").string();
}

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

void write_overlays(const Args& a, const DatasetGt& gt, const GroupedPredictions& grouped,
                    const ModelSet& models) {
  const fs::path dir = a.overlays;
  fs::create_directories(dir);
  int written = 0;
  std::vector<cv::Mat> tiles;
  std::vector<std::string> names;
  constexpr size_t kSheetFrames = 12;  // the contact sheet: the first frames written, 3 a row
  for (size_t i = 0; i < gt.frames.size(); ++i) {
    if (grouped.per_frame[i].empty()) continue;
    if (a.overlay_limit > 0 && written >= a.overlay_limit) break;
    const data::FrameId& id = gt.frames[i];
    const cv::Mat rgb = data::read_color_image(gt.colour[i], {}, true);
    // The prediction beside the ground truth, at least 640 pixels wide each.
    const cv::Mat img =
        draw_prediction_and_truth(rgb, gt.K[i], grouped.per_frame[i], gt.gt[i].objects, models);
    char name[64];
    std::snprintf(name, sizeof(name), "%04d_%06d.png", id.sequence, id.frame);
    data::write_color_png(dir / name, img);
    if (tiles.size() < kSheetFrames) {
      tiles.push_back(img);
      names.push_back(id.short_name() + ": " + std::to_string(grouped.per_frame[i].size()) + " predicted, " +
                      std::to_string(gt.gt[i].objects.size()) + " true");
    }
    ++written;
  }
  if (!tiles.empty()) data::write_color_png(dir / "contact_sheet.png", contact_sheet(tiles, names, 3, 640));
  say("wrote " + std::to_string(written) +
      " overlay images (prediction | ground truth) and contact_sheet.png to " + dir.string());
}

// The frames of `gt` up to max_frames (list order), for a checkpoint evaluated on a prefix of the split.
DatasetGt first_frames(const DatasetGt& gt, size_t n) {
  if (n >= gt.frames.size()) return gt;
  DatasetGt out = gt;
  out.frames.resize(n);
  out.gt.resize(n);
  out.K.resize(n);
  out.colour.resize(n);
  out.index.clear();
  for (size_t i = 0; i < n; ++i)
    out.index.emplace(std::make_pair(gt.frames[i].sequence, gt.frames[i].frame), i);
  return out;
}

DatasetGt read_gt(const std::string& root, const std::string& split, Stopwatch& clock) {
  // A progress line that rewrites itself on a terminal; logs (not a TTY) get only the summary line below.
  const bool tty = ::isatty(2) != 0;
  DatasetGt gt = load_dataset_gt(root, split, [tty](size_t done, size_t n) {
    if (tty)
      std::cerr << "\rkgpose_eval: reading ground truth " << done << "/" << n << " frames" << std::flush;
  });
  if (tty) std::cerr << "\n";
  say("split '" + split + "' = " + gt.split_file.string() + ": " + std::to_string(gt.frames.size()) +
      " frames, read in " + seconds(clock.lap()));
  return gt;
}

// Everything after the rows are read: grouping, scoring, the table and the report files. Shared by --gt,
// --predictions and --checkpoint, so all three print and write the same layout. kp_offsets, segmentation: the
// network's keypoint-offset errors and point segmentation (empty when scoring a CSV).
void score_and_report(const Args& a, const DatasetGt& gt, const std::vector<BopEstimate>& rows,
                      SymmetricSet sym, const std::map<int, KeypointOffsetStats>& kp_offsets,
                      const SegmentationStats& segmentation, const SegmentationStats& pixel_segmentation,
                      Stopwatch& clock) {
  const std::vector<int> classes = gt_class_ids(gt);
  const ModelSet models = load_model_set(gt.models, classes);
  say("model points of " + std::to_string(classes.size()) + " classes + k-d trees in " +
      seconds(clock.lap()));
  const GroupedPredictions grouped = group_predictions(rows, gt);
  if (grouped.lower_score_dropped > 0) {
    say(std::to_string(grouped.lower_score_dropped) +
        " rows are extra estimates of an (image, object) already estimated; the highest score is kept");
  }
  if (grouped.not_in_gt > 0) {
    say(std::to_string(grouped.not_in_gt) +
        " estimates are of objects not in their image's ground truth; ignored (the protocol has no "
        "false-positive "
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
  EvalSummary summary = summarize(scores, sym);
  add_keypoint_offsets(summary, kp_offsets);
  add_segmentation(summary, segmentation, pixel_segmentation);
  say("scored " + std::to_string(scores.size()) + " instances (ADD, ADD-S) on " +
      std::to_string(num_threads()) + " threads in " + seconds(clock.lap()));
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
    // Each class's curves in one figure beside it: curves.png -> curves_per_class.png.
    const fs::path per_class =
        fs::path(a.curves).replace_filename(fs::path(a.curves).stem().string() + "_per_class.png");
    write_class_curves_png(per_class, scores, sym);
    say("wrote " + a.curves + " and " + per_class.string());
  }
  if (!a.overlays.empty()) write_overlays(a, gt, grouped, models);
}

// The model's config for evaluation: the network settings always come from the checkpoint (the weights must
// match them); --config supplies everything else (dataset root, splits, symmetric set, eval.*); --set and
// --dataset apply last.
model::Config evaluation_config(const Args& a, const model::LoadedModel& m) {
  model::Config cfg = m.config;
  // With --untrained, m.config already is --config with its --set overrides (network_to_score read it).
  if (!a.config.empty() && !a.untrained) {
    model::Config file = model::load_config(a.config, a.overrides);
    model::Config probe = cfg;  // the checkpoint's config with the file's model section
    probe.model = file.model;
    const bool same_net = probe == cfg;
    if (!same_net || file.data.n_points != cfg.data.n_points ||
        file.data.image_height != cfg.data.image_height || file.data.image_width != cfg.data.image_width) {
      say("note: " + a.config +
          " describes a different network than the checkpoint; the checkpoint's model.* "
          "keys and data.n_points / image_height / image_width are used");
    }
    file.model = cfg.model;
    file.data.n_points = cfg.data.n_points;
    file.data.image_height = cfg.data.image_height;
    file.data.image_width = cfg.data.image_width;
    cfg = file;
  }
  if (!a.dataset.empty()) model::use_dataset_root(cfg, a.dataset);
  KG_CHECK(!cfg.data.root.empty(),
           "no dataset root: the checkpoint's config has an empty data.root; give --dataset "
           "ROOT or --set data.root=ROOT");
  return cfg;
}

// --checkpoint's weights, or with --untrained the network a training run of --config starts from.
model::LoadedModel network_to_score(const Args& a) {
  if (!a.untrained) return model::load_model(a.checkpoint, a.overrides);
  model::Config cfg = model::load_config(a.config, a.overrides);
  if (!a.dataset.empty()) model::use_dataset_root(cfg, a.dataset);
  return model::untrained_model(cfg);
}

std::vector<BopEstimate> predict_network(const Args& a, std::string& split, std::string& root,
                                         std::map<int, KeypointOffsetStats>& kp_offsets,
                                         SegmentationStats& segmentation,
                                         SegmentationStats& pixel_segmentation, Stopwatch& clock) {
  const model::LoadedModel m = network_to_score(a);
  const model::Config cfg = evaluation_config(a, m);
  const std::string what = a.untrained ? "untrained network of " + a.config + " (as training starts: seed " +
                                             std::to_string(cfg.train.seed) + ")"
                                       : "checkpoint " + a.checkpoint + " (step " + std::to_string(m.step) +
                                             ", epoch " + std::to_string(m.epoch) + ")";
  say(what + ", " + std::to_string(m.net->num_parameters()) + " parameters, ready in " +
      seconds(clock.lap()));
  if (!a.split_given) split = cfg.eval.split;
  root = cfg.data.root;
  if (a.recalibrate_bn > 0) {
    const model::PreciseBnResult r = model::recalibrate_batch_norm(
        *m.net, cfg, cfg.data.train_split, a.recalibrate_bn, static_cast<uint64_t>(cfg.train.seed));
    say("batch-norm statistics re-estimated over " + std::to_string(r.batches) + " batches (" +
        std::to_string(r.frames) + " frames of '" + cfg.data.train_split + "') in " + seconds(clock.lap()));
  }
  ModelPredictOptions opt;
  opt.max_frames = a.max_frames;
  opt.batch_size = a.batch_size > 0 ? a.batch_size : cfg.eval.batch_size;
  opt.progress = ::isatty(2) != 0;
  opt.gt_segments = a.gt_segments;
  if (a.gt_segments) say("oracle: the pose branch uses the ground-truth segments of the sampled points");
  say("pose: " + cfg.eval.pose_solver +
      (cfg.eval.icp_iterations > 0
           ? ", refined by ICP on each segment's depth pixels (" + std::to_string(cfg.eval.icp_iterations) +
                 " iterations; --set eval.icp_iterations=0 for the network's poses alone)"
           : ", no refinement"));
  const SplitPredictions p = predict_split(*m.net, cfg, split, opt);
  double net_time = 0;
  for (double s : p.seconds) net_time += s;
  char buf[160];
  std::snprintf(buf, sizeof(buf),
                "predicted %zu frames in %s (network + selection %.4f s per frame, batch %lld)", p.ids.size(),
                seconds(clock.lap()).c_str(),
                net_time / static_cast<double>(std::max<size_t>(1, p.ids.size())),
                static_cast<long long>(opt.batch_size));
  say(buf);
  if (p.depth_failures > 0) {
    say(std::to_string(p.depth_failures) +
        " frames have too few valid depth pixels to preprocess; their objects "
        "count as misses. First: " +
        p.depth_failure_messages.front());
  }
  if (p.nonfinite_dropped > 0) {
    say(std::to_string(p.nonfinite_dropped) + " detections had a non-finite pose and were left out (misses)");
    if (p.unrefined > 0)
      say(std::to_string(p.unrefined) +
          " detections of classes without model points (models/<class>/points.xyz) " +
          "were not refined by ICP");
  }
  kp_offsets = p.kp_offsets;
  segmentation = p.segmentation;
  pixel_segmentation = p.pixel_segmentation;
  return to_bop_rows(p);
}

int run(Args a) {
  const int modes = int(a.gt) + int(!a.predictions.empty()) + int(!a.checkpoint.empty()) + int(a.untrained);
  KG_CHECK(modes == 1, "give exactly one of --checkpoint DIR, --untrained, --predictions FILE.csv or --gt");
  KG_CHECK(a.from_network() || !a.dataset.empty(), "--dataset ROOT is required with --predictions and --gt");
  KG_CHECK(!a.untrained || !a.config.empty(), "--untrained needs --config FILE (the network and its seed)");
  KG_CHECK(a.config.empty() || a.from_network(),
           "--config needs --checkpoint DIR (the weights to evaluate) or --untrained");
  KG_CHECK(a.save_predictions.empty() || a.from_network(),
           "--save-predictions needs --checkpoint DIR or --untrained");
  KG_CHECK(!a.gt_segments || a.from_network(),
           "--gt-segments needs --checkpoint DIR or --untrained (it changes the network's input, not a "
           "predictions file)");
  KG_CHECK(a.max_frames >= 0, "--max-frames must be >= 0, got ", a.max_frames);
  KG_CHECK(a.recalibrate_bn <= model::kMaxPreciseBnBatches, "--recalibrate-bn ", a.recalibrate_bn,
           ": at most ", model::kMaxPreciseBnBatches,
           " batches (the statistics settle within a few hundred)");
  check_thread_count(a.threads, "--threads");
  if (a.threads > 0) set_num_threads(a.threads);
  const bool predictions_to_folder = !a.out.empty() && fs::path(a.out).extension() != ".json";
  resolve_out(a);
  if (!a.from_network() && predictions_to_folder) a.save_predictions.clear();
  const SymmetricSet sym = parse_symmetric_set(a.symmetric);
  Stopwatch clock, total;

  std::vector<BopEstimate> rows;
  if (a.from_network()) {
    std::string split = a.split, root;
    std::map<int, KeypointOffsetStats> kp_offsets;
    SegmentationStats segmentation, pixel_segmentation;
    const std::vector<BopEstimate> predicted =
        predict_network(a, split, root, kp_offsets, segmentation, pixel_segmentation, clock);
    DatasetGt gt = read_gt(root, split, clock);
    if (a.max_frames > 0) gt = first_frames(gt, static_cast<size_t>(a.max_frames));
    // Scored from the file on disk (the user's --save-predictions, else a temporary one).
    const bool keep = !a.save_predictions.empty();
    const fs::path csv =
        keep ? fs::path(a.save_predictions)
             : fs::temp_directory_path() / ("kgpose_eval_pred_" + std::to_string(::getpid()) + ".csv");
    write_bop_csv(csv, predicted);
    try {
      rows = read_bop_csv(csv, read_options(gt, split));
    } catch (...) {
      if (!keep) fs::remove(csv);
      throw;
    }
    if (keep) {
      say("wrote " + std::to_string(predicted.size()) + " BOP rows to " + csv.string());
    } else {
      fs::remove(csv);
    }
    score_and_report(a, gt, rows, sym, kp_offsets, segmentation, pixel_segmentation, clock);
    say("total " + seconds(total.lap()));
    return 0;
  }

  const DatasetGt gt = read_gt(a.dataset, a.split, clock);
  const BopReadOptions opt = read_options(gt, a.split);
  if (a.gt) {
    // Through the whole path: GT → BOP CSV on disk → strict reader → scoring. Must give 100.
    const fs::path tmp =
        fs::temp_directory_path() / ("kgpose_eval_gt_" + std::to_string(::getpid()) + ".csv");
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
    KG_CHECK(!rows.empty() || a.allow_empty, a.predictions,
             " holds no prediction row (empty, or a header only): every instance would score 0; pass "
             "--allow-empty "
             "to score it anyway");
    say("read " + std::to_string(rows.size()) + " rows from " + a.predictions + " in " +
        seconds(clock.lap()));
  }
  score_and_report(a, gt, rows, sym, {}, {}, {}, clock);
  say("total " + seconds(total.lap()));
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "kgpose_eval: YCB-Video pose evaluation (ADD-S / ADD(S) AUC up to 0.1 m, ADD-S < 2 cm) of BOP-format "
      "predictions against a YCB-Video-layout dataset root.\n"
      "  kgpose_eval --checkpoint DIR [--config FILE] [--dataset ROOT] [--split S] [--max-frames N] [--out "
      "DIR]\n"
      "  kgpose_eval --untrained --config FILE [--dataset ROOT] ...   (the network training starts from)\n"
      "  kgpose_eval --predictions FILE.csv --dataset ROOT [--split keyframe]\n"
      "  kgpose_eval --gt --dataset ROOT            (ground truth scored against itself: must print 100)\n"
      "BOP ids: scene_id = sequence (48 for data/0048), im_id = frame (1 for 000001), obj_id = class 1..21."};
  Args a;
  app.add_option("--predictions", a.predictions,
                 "BOP results CSV: scene_id,im_id,obj_id,score,R,t,time (t in mm)");
  app.add_flag("--gt", a.gt, "score the ground truth against itself through the CSV path (sanity check)");
  app.add_option("--dataset", a.dataset, "YCB-Video root (data/, models/, image_sets/ or *_data_list.txt)");
  app.add_option(
         "--split", a.split,
         "keyframe | test | NAME (image_sets/NAME.txt) | PATH to a list (--checkpoint: default eval.split)")
      ->capture_default_str();
  app.add_option("--out", a.out,
                 "JSON report (PATH.json), or a folder for report.json, report.csv, curves.png and, with "
                 "--checkpoint or --untrained, predictions.csv");
  app.add_option("--csv", a.csv, "CSV report");
  app.add_option("--curves", a.curves, "PNG of the accuracy-threshold curves (ALL)");
  app.add_option("--overlays", a.overlays, "folder for overlay PNGs of the predictions");
  app.add_option("--overlay-limit", a.overlay_limit, "at most this many overlay images (0 = all)")
      ->capture_default_str();
  app.add_option("--symmetric", a.symmetric, "symmetric set for ADD(S): ycb {13,16,19,20,21} | bop")
      ->capture_default_str();
  app.add_option("--threads", a.threads, "compute threads (0 = default)");
  app.add_option("--checkpoint", a.checkpoint,
                 "checkpoint folder to evaluate (model.safetensors + state.json)");
  app.add_flag(
      "--untrained", a.untrained,
      "evaluate the network a training run of --config starts from (its seeded initialisation): the floor "
      "a trained model is compared with");
  app.add_option(
      "--config", a.config,
      "YAML config: with --checkpoint the dataset/eval settings (the network's come from the checkpoint); "
      "with --untrained the network too");
  app.add_option("--set", a.overrides,
                 "config override key=value (repeatable; with --checkpoint or --untrained)");
  app.add_option("--max-frames", a.max_frames, "evaluate only the first N frames of the split (0 = all)")
      ->capture_default_str();
  app.add_option("--batch-size", a.batch_size, "frames per network call (0 = the config's eval.batch_size)");
  app.add_option(
         "--recalibrate-bn", a.recalibrate_bn,
         "with --checkpoint: re-estimate the batch-norm running statistics over N batches of the config's "
         "training split before predicting (precise BN; 0 = use the checkpoint's)")
      ->check(CLI::NonNegativeNumber);
  app.add_flag(
      "--gt-segments", a.gt_segments,
      "with --checkpoint: an oracle diagnostic, the pose branch on the ground-truth labels of the sampled "
      "points instead of the predicted segmentation (scores the pose heads apart from the segmentation)");
  app.add_flag("--allow-empty", a.allow_empty,
               "with --predictions: score a CSV without any row (every instance missed) instead of an error");
  app.add_option("--save-predictions", a.save_predictions,
                 "BOP results CSV of the network's detections (t in mm)");
  CLI11_PARSE(app, argc, argv);
  a.split_given = app.count("--split") > 0;
  try {
    return run(a);
  } catch (const std::exception& e) {
    std::cerr << "kgpose_eval: error: " << e.what() << "\n";
    return 1;
  }
}

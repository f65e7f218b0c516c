// kgpose_train: trains KGpose from a YAML config (train/trainer.h), with dotted --set overrides, a run
// directory and exact resume. Exit codes: 0 finished or stopped at a limit, 130 interrupted by Ctrl-C
// (checkpoint saved; 143 for SIGTERM, 129 for SIGHUP), 3 non-finite loss (last good checkpoint kept), 2 usage
// or config error (also a run directory in use by another kgpose_train), 1 any other error.
//
// Under `mpirun -np W` it trains data-parallel (train/trainer.h): every process runs this main; the command
// line, config and run directory are resolved on every rank and the ranks agree on failures before training
// (all exit 2 together); rank 0 alone prints progress and messages. An error during training on any rank
// aborts the whole MPI job (the other ranks may be blocked in a collective).
#include <chrono>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <iostream>
#include <optional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "core/check.h"
#include "eval/model_predict.h"
#include "eval/report.h"
#include "model/checkpoint.h"
#include "model/config.h"
#include "train/distributed.h"
#include "train/run_lock.h"
#include "train/trainer.h"

namespace fs = std::filesystem;
using namespace kg;
using namespace kg::train;

namespace {

struct UsageError : Error {
  using Error::Error;
};

// Rank 0's messages; errors of other ranks carry their rank (set in main).
bool g_main_rank = true;
std::string g_rank_tag;

void say(const std::string& msg) {
  if (g_main_rank) std::cerr << "kgpose_train: " << msg << "\n";
}
void say_error(const std::string& msg) {
  std::cerr << "kgpose_train" << g_rank_tag << ": error: " << msg << "\n";
}

// A stream that drops everything (CLI11's help and parse errors on ranks other than 0).
struct NullBuf : std::streambuf {
  int overflow(int c) override { return c; }
};

// Set-up errors are usually the same on every rank (one config, one command line): rank 0 prints its own,
// another rank only an error rank 0 did not have. Returns whether any rank failed (every rank calls it).
bool any_rank_failed(const Distributed& dist, const std::string& error) {
  const bool failed = !error.empty();
  if (!dist.any(failed)) return false;
  char root_failed = dist.is_main() && failed;
  dist.broadcast_bytes(&root_failed, 1);
  if (failed && (dist.is_main() || !root_failed)) say_error(error);
  if (dist.is_main() && !failed)
    say_error("another process failed to set up (its message follows or is above)");
  return true;
}

std::string percent(double v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.2f", v);
  return buf;
}

// The run-name timestamp, taken on rank 0 and shared, so that every rank names the same directory.
std::string timestamp(const Distributed& dist) {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  localtime_r(&now, &tm);
  char buf[32] = {};
  std::strftime(buf, sizeof(buf), "%Y%m%d-%H%M%S", &tm);
  dist.broadcast_bytes(buf, sizeof(buf));
  buf[sizeof(buf) - 1] = 0;
  return buf;
}

// The newest runs/<stem>-* directory holding a complete checkpoint (names end in a sortable timestamp).
std::optional<fs::path> newest_run(const std::string& stem) {
  std::optional<fs::path> best;
  if (!fs::is_directory("runs")) return best;
  for (const auto& e : fs::directory_iterator("runs")) {
    const std::string name = e.path().filename().string();
    if (!e.is_directory() || name.rfind(stem + "-", 0) != 0) continue;
    if (!model::find_latest_checkpoint(e.path())) continue;
    if (!best || name > best->filename().string()) best = e.path();
  }
  return best;
}

struct Plan {
  fs::path run_dir, checkpoint;  // checkpoint empty: a fresh run
  // Damaged step checkpoints newer than `checkpoint` (`--resume auto` or a run directory): reported, and
  // moved aside once this process holds the run directory's lock, so that the resumed run never overwrites
  // them.
  std::vector<model::SkippedCheckpoint> skipped;
};

// A file-system error (a symlink loop, an over-long name, no permission) as a user-facing message.
std::string describe(const fs::filesystem_error& e) {
  std::string where = e.path1().empty() ? std::string() : " " + e.path1().string();
  return "cannot access" + where + ": " + e.code().message();
}

// Resolves --run-dir / --resume into the run directory and the checkpoint to continue from.
Plan resolve(const std::string& config, const std::string& run_dir, const std::optional<std::string>& resume,
             const std::string& stamp) {
  Plan p;
  const std::string stem = config.empty() ? "run" : fs::path(config).stem().string();
  if (!resume) {
    if (config.empty()) throw UsageError("--config FILE is required (or --resume to continue a run)");
    p.run_dir = run_dir.empty() ? fs::path("runs") / (stem + "-" + stamp) : fs::path(run_dir);
    if (model::find_latest_checkpoint(p.run_dir))
      throw UsageError(
          "run directory " + p.run_dir.string() +
          " already holds checkpoints: continue it with --resume auto, or choose another --run-dir");
    return p;
  }
  if (*resume == "auto") {
    if (!run_dir.empty()) {
      p.run_dir = run_dir;
    } else {
      if (config.empty()) throw UsageError("--resume auto needs --run-dir DIR or --config FILE");
      auto r = newest_run(stem);
      if (!r) throw UsageError("--resume auto: no run directory runs/" + stem + "-* with a checkpoint");
      p.run_dir = *r;
    }
    auto ck = model::find_latest_checkpoint(p.run_dir, &p.skipped);
    if (!ck) {
      std::string why;
      for (const model::SkippedCheckpoint& s : p.skipped) why += "\n  skipped: " + s.reason;
      throw UsageError("--resume auto: no complete checkpoint under " + (p.run_dir / "checkpoints").string() +
                       why);
    }
    p.checkpoint = *ck;
    return p;
  }
  const fs::path dir = *resume;
  if (fs::exists(dir / "state.json")) {
    p.checkpoint = dir;
    const fs::path parent = fs::absolute(dir).lexically_normal().parent_path();
    if (!run_dir.empty())
      p.run_dir = run_dir;
    else if (parent.filename() == "checkpoints")
      p.run_dir = parent.parent_path();
    else
      throw UsageError("--resume " + dir.string() + ": not inside <run>/checkpoints/; give --run-dir DIR");
  } else if (fs::is_directory(dir / "checkpoints")) {
    p.run_dir = run_dir.empty() ? dir : fs::path(run_dir);
    auto ck = model::find_latest_checkpoint(dir, &p.skipped);
    if (!ck) {
      std::string why;
      for (const model::SkippedCheckpoint& s : p.skipped) why += "\n  skipped: " + s.reason;
      throw UsageError("--resume " + dir.string() + ": no complete checkpoint under " +
                       (dir / "checkpoints").string() + why);
    }
    p.checkpoint = *ck;
  } else {
    throw UsageError("--resume " + dir.string() +
                     ": neither a checkpoint directory (state.json) nor a run directory");
  }
  model::verify_checkpoint(p.checkpoint);
  return p;
}

ValidationResult validate(nn::kgpose::KGposeNet& net, const model::Config& cfg) {
  eval::ModelPredictOptions o;
  o.max_frames = cfg.eval.max_frames;
  o.batch_size = cfg.eval.batch_size;
  const eval::EvalSummary s = eval::evaluate_model(net, cfg, cfg.eval.split, o);
  ValidationResult v;
  v.adds_auc = s.all.adds_auc;
  v.addsym_auc = s.all.addsym_auc;
  v.add_auc = s.all.add_auc;
  v.adds_2cm = s.all.adds_2cm;
  v.instances = s.instances;
  v.missed = s.missed;
  v.median_t_cm = s.errors.median_t_cm;
  v.median_r_deg = s.errors.median_r_deg;
  v.pred_yaw_spread_deg = s.orientation.pred_yaw_spread_deg;
  v.true_yaw_spread_deg = s.orientation.true_yaw_spread_deg;
  v.median_yaw_err_deg = s.orientation.median_yaw_err_deg;
  v.median_r_shape_deg = s.orientation.median_r_shape_deg;
  v.kp_offset_cm = s.kp_offsets.mean_over_keypoints_cm();
  v.seg_accuracy_pct = s.segmentation.accuracy_pct();
  v.seg_miou_pct = s.segmentation.mean_iou_pct();
  v.classes = eval::class_diagnostics_json(s);
  return v;
}

}  // namespace

int main(int argc, char** argv) {
  // First: MPI may remove its own arguments from argv. Without MPI (or started directly) a group of one.
  std::optional<Distributed> group;
  try {
    group.emplace(argc, argv);
  } catch (const Error& e) {
    std::cerr << "kgpose_train: error: " << e.what() << "\n";
    return 1;
  }
  const Distributed& dist = *group;
  g_main_rank = dist.is_main();
  if (dist.world_size() > 1) g_rank_tag = " [rank " + std::to_string(dist.rank()) + "]";
  NullBuf null_buf;
  std::ostream null_out(&null_buf);
  std::ostream& cli_out = dist.is_main() ? std::cout : null_out;
  std::ostream& cli_err = dist.is_main() ? std::cerr : null_out;

  CLI::App app{"kgpose_train: train KGpose from a YAML config (see configs/*.yaml)."};
  std::string config, run_dir;
  std::vector<std::string> sets;
  std::optional<std::string> resume;
  bool quiet = false;
  app.add_option("--config", config, "YAML config file (configs/synthetic.yaml, configs/ycb.yaml, ...)");
  app.add_option("--set", sets, "override a config key: --set train.lr=0.001 (repeatable)")->take_all();
  app.add_option("--run-dir", run_dir, "run directory (default runs/<config stem>-<timestamp>)");
  app.add_option("--resume", resume,
                 "continue from the latest checkpoint (auto), a checkpoint or a run directory")
      ->expected(0, 1)
      ->default_str("auto");
  app.add_flag("--quiet", quiet, "no progress bar");
  app.footer(
      "Exit codes: 0 done or stopped at train.max_steps / max_minutes, 130 interrupted (Ctrl-C; a "
      "checkpoint is saved; 143 SIGTERM, 129 SIGHUP, likewise), 3 non-finite loss, 2 usage or config error "
      "(or the run directory is in use), 1 other error.");
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e, cli_out, cli_err);
  } catch (const CLI::ParseError& e) {
    app.exit(e, cli_out, cli_err);
    return 2;
  }
  if (resume && resume->empty()) resume = "auto";

  Plan plan;
  model::Config cfg;
  std::optional<RunDirLock> lock;  // rank 0: held until exit
  std::string setup_error;
  try {
    plan = resolve(config, run_dir, resume, timestamp(dist));
    // A resumed run without --config continues with the config saved in its run directory.
    const fs::path cfg_file = !config.empty() ? fs::path(config) : plan.run_dir / "config.yaml";
    cfg = model::load_config(cfg_file, sets);
    if (cfg.data.root.empty() || !fs::is_directory(cfg.data.root))
      throw UsageError("data.root = '" + cfg.data.root + "' (from " + cfg_file.string() +
                       "): no such directory; generate one with kgpose_synth or set --set data.root=DIR");
    // One writer per run directory (train/run_lock.h); then the damaged checkpoints go out of its way.
    if (dist.is_main()) {
      lock.emplace(plan.run_dir);
      for (const model::SkippedCheckpoint& s : plan.skipped) {
        const fs::path to = model::set_aside_damaged_checkpoint(s.dir);
        say("skipped damaged checkpoint " + s.dir.string() + " (moved to " + to.string() + "): " + s.reason);
      }
    }
  } catch (const Error& e) {
    setup_error = e.what();
  } catch (const fs::filesystem_error& e) {
    setup_error = describe(e);
  } catch (const std::exception& e) {
    setup_error = e.what();
  }
  // Every rank resolved the same command line; if any failed (a file missing on one machine), all stop here.
  if (any_rank_failed(dist, setup_error)) return 2;

  try {
    TrainerOptions opt;
    opt.resume = plan.checkpoint;
    opt.validate = validate;
    opt.dist = &dist;
    if (!quiet) opt.progress = &std::cerr;
    std::optional<Trainer> trainer;
    std::string config_error;
    try {
      trainer.emplace(cfg, plan.run_dir, opt);  // checks train.batch_size against the world size
    } catch (const Error& e) {
      config_error = e.what();
    }
    if (any_rank_failed(dist, config_error)) return 2;
    say("run directory " + plan.run_dir.string() +
        (plan.checkpoint.empty() ? "" : ", resuming from " + plan.checkpoint.string()));
    if (dist.world_size() > 1)
      say("data parallel: " + dist.description() + "; global batch " + std::to_string(cfg.train.batch_size) +
          " = " + std::to_string(dist.world_size()) + " x " +
          std::to_string(cfg.train.batch_size / dist.world_size()) + ", BatchNorm " +
          (cfg.train.sync_bn ? "synchronised" : "per process"));
    const TrainResult r = trainer->run();
    say(std::string(train_status_name(r.status)) + ": " + r.message);
    if (r.last_validation)
      say("last validation on '" + cfg.eval.split + "': ADD-S AUC " + percent(r.last_validation->adds_auc) +
          ", ADD(S) AUC " + percent(r.last_validation->addsym_auc));
    if (r.best_adds_auc >= 0)
      say("best validation ADD-S AUC " + percent(r.best_adds_auc) + " (" +
          (plan.run_dir / "checkpoints" / "best").string() + ")");
    return train_exit_code(r.status, r.stop_signal);
  } catch (const fs::filesystem_error& e) {
    say_error(describe(e));
    if (dist.world_size() > 1) dist.abort(1);
    return 1;
  } catch (const std::exception& e) {
    say_error(e.what());
    // The other ranks may be waiting in a collective for this one: end the whole job.
    if (dist.world_size() > 1) dist.abort(1);
    return 1;
  }
}

// The training loop (see trainer.h). One step: dropout reseed -> batch_to_tensors -> forward -> losses ->
// (data-parallel: loss all-reduce) -> non-finite check -> backward -> (gradient all-reduce, after_backward
// hook)
// -> AdamW step -> one-cycle step -> (stop agreement) -> logs -> checkpoints.
#include "train/trainer.h"

#include <array>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <iostream>
#include <limits>
#include <optional>
#include <sstream>
#include <vector>

#include "core/atomic_file.h"
#include "core/check.h"
#include "core/ops.h"
#include "core/parallel.h"
#include "core/random.h"
#include "data/dataloader.h"
#include "model/batch_tensors.h"
#include "model/checkpoint.h"
#include "model/net_factory.h"
#include "model/precise_bn.h"
#include "nn/dropout.h"
#include "train/crop_pretrain.h"
#include "train/distributed.h"
#include "train/distributed_grad.h"
#include "train/grad_norms.h"
#include "train/metrics_log.h"
#include "train/optim_setup.h"
#include "train/pose_loss.h"

namespace kg::train {

namespace fs = std::filesystem;

namespace {

volatile std::sig_atomic_t g_stop = 0;
volatile std::sig_atomic_t g_stop_signal = 0;  // the signal that set g_stop, 0 for request_stop()

extern "C" void on_sigint(int sig) {
  if (!g_stop) g_stop_signal = sig;
  g_stop = 1;
}

// Installs on_sigint for SIGINT, SIGTERM and SIGHUP with SA_RESETHAND (a second signal of the same kind gets
// the default action and kills the process; the checkpoint writes are atomic, so that is safe) and restores
// the previous handlers on destruction. SIGTERM is what a batch scheduler or `kill` sends before SIGKILL,
// SIGHUP what a closed terminal sends: both save like Ctrl-C (unless the process started with them ignored,
// as under nohup). With `usr1` (data-parallel runs) SIGUSR1 requests a stop too: Open MPI's mpirun turns
// Ctrl-C into killing the job but forwards SIGUSR1 to every rank, so `kill -USR1 <mpirun pid>` stops all
// ranks with a checkpoint.
class SigintScope {
 public:
  SigintScope(bool on, bool usr1) : on_(on), usr1_(on && usr1) {
    if (!on_) return;
    struct sigaction sa {};
    sa.sa_handler = on_sigint;
    sigemptyset(&sa.sa_mask);
    sa.sa_flags = SA_RESETHAND;
    for (size_t i = 0; i < kSignals.size(); ++i) {
      sigaction(kSignals[i], nullptr, &old_[i]);
      // An ignored SIGTERM / SIGHUP stays ignored (`nohup kgpose_train ...` must survive the terminal
      // closing).
      installed_[i] = kSignals[i] == SIGINT || old_[i].sa_handler != SIG_IGN;
      if (installed_[i]) sigaction(kSignals[i], &sa, nullptr);
    }
    if (usr1_) sigaction(SIGUSR1, &sa, &old_usr1_);
  }
  ~SigintScope() {
    if (on_)
      for (size_t i = 0; i < kSignals.size(); ++i)
        if (installed_[i]) sigaction(kSignals[i], &old_[i], nullptr);
    if (usr1_) sigaction(SIGUSR1, &old_usr1_, nullptr);
  }
  SigintScope(const SigintScope&) = delete;
  SigintScope& operator=(const SigintScope&) = delete;

 private:
  static constexpr std::array<int, 3> kSignals = {SIGINT, SIGTERM, SIGHUP};
  bool on_, usr1_;
  std::array<struct sigaction, 3> old_{};
  std::array<bool, 3> installed_{};
  struct sigaction old_usr1_ {};
};

// Restores the compute thread count that was set before the run (deterministic mode changes it).
class ThreadScope {
 public:
  explicit ThreadScope(int n) : prev_(num_threads()) {
    if (n > 0) set_num_threads(n);
  }
  ~ThreadScope() { set_num_threads(prev_); }
  ThreadScope(const ThreadScope&) = delete;
  ThreadScope& operator=(const ThreadScope&) = delete;

 private:
  int prev_;
};

// Dropout / Dropout2d streams of the network by module name (depth-first order, stable for a config).
std::vector<std::pair<std::string, Generator*>> dropout_streams(const nn::Module& m) {
  std::vector<std::pair<std::string, Generator*>> out;
  for (const auto& [name, mod] : m.named_modules()) {
    if (const auto* d = dynamic_cast<const nn::Dropout*>(mod)) out.emplace_back(name, &d->generator());
    if (const auto* d = dynamic_cast<const nn::Dropout2d*>(mod)) out.emplace_back(name, &d->generator());
  }
  return out;
}

data::LoaderOptions loader_options(const model::Config& cfg, uint64_t seed, int rank, int world_size) {
  data::LoaderOptions lo;
  lo.batch_size = cfg.train.batch_size / world_size;  // train.batch_size is the global batch
  // The loader always builds batches on background threads; data.num_workers = 0 means one.
  lo.num_workers = static_cast<int>(std::max<int64_t>(1, cfg.data.num_workers));
  lo.nice = static_cast<int>(cfg.data.loader_nice);
  lo.shuffle = true;
  lo.drop_last = true;
  lo.seed = seed;
  // A kgpose_synth root lists its frames as real-layout frames only: mixing applies to YCB roots.
  lo.real_ratio = cfg.data.kind == "ycb" ? cfg.data.real_ratio : -1.0;
  lo.rank = rank;
  lo.world_size = world_size;
  return lo;
}

std::string fmt(double v) {
  std::ostringstream os;
  os << v;
  return os.str();
}

double now_seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

double unix_time() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// Keeps only the metrics.jsonl records of steps <= step (a resumed run rewrites what followed its
// checkpoint).
void truncate_metrics(const fs::path& path, int64_t step) {
  if (!fs::exists(path)) return;
  std::istringstream in(read_text_file(path));
  std::string line, kept;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    nlohmann::json j = nlohmann::json::parse(line, nullptr, false);
    if (j.is_discarded() || !j.contains("step") || !j["step"].is_number_integer())
      continue;  // a torn last line
    if (j["step"].get<int64_t>() <= step) kept += line + "\n";
  }
  write_text_atomically(path, kept);
}

// ---- data parallel (world_size > 1) ----

// The loss terms of the global batch from every rank's terms of its share (one all-reduce; see trainer.h):
// seg is a mean over points (equal counts per rank), kp / geom / t are sums over samples, rot is a mean over
// the objects of the whole batch. A non-finite term on any rank makes the global one non-finite.
struct GlobalLosses {
  std::map<std::string, double> values;
  std::string first_non_finite;  // "" when all are finite
  int64_t bad_ranks = 0;         // ranks with a non-finite local term
  int64_t objects = 0;           // object instances of the global batch (rot's denominator)
};

// The loss terms beside the paper's (the object crops' pose loss, the pixel segmentation): each rank's own,
// each weighted into `total`, which is added to the paper's total; `values` holds them unweighted for the
// log.
struct ExtraLosses {
  std::map<std::string, double> values;
  Tensor total;  // undefined when there is none
  double total_value = 0;
  void add_weighted(const Tensor& weighted) {
    total = total.defined() ? add(total, weighted) : weighted;
    total_value = total.item();
  }
  std::string first_non_finite() const {
    for (const auto& [k, v] : values)
      if (!std::isfinite(v)) return k;
    return std::isfinite(total_value) ? "" : "extra";
  }
};

GlobalLosses reduce_losses(const Distributed& dist, const LossTerms& terms, int64_t objects,
                           const LossWeights& w, const ExtraLosses& extra) {
  const std::map<std::string, double> local = terms.values();
  const bool bad = !terms.first_non_finite().empty() || !extra.first_non_finite().empty();
  std::vector<double> v = {local.at("seg"),
                           local.at("kp"),
                           local.at("geom"),
                           local.at("t"),
                           objects > 0 ? local.at("rot") * static_cast<double>(objects) : 0.0,
                           static_cast<double>(objects),
                           bad ? 1.0 : 0.0,
                           extra.total_value};
  for (const auto& [k, x] : extra.values) v.push_back(x);  // the same keys on every rank (one config)
  v = dist.all_reduce_sum(std::move(v));
  GlobalLosses g;
  const double W = dist.world_size();
  g.objects = std::llround(v[5]);
  g.bad_ranks = std::llround(v[6]);
  const double seg = v[0] / W, kp = v[1], geom = v[2], t = v[3];
  const double rot = g.objects > 0 ? v[4] / v[5] : 0.0;
  g.values = {
      {"seg", seg},
      {"kp", kp},
      {"geom", geom},
      {"t", t},
      {"rot", rot},
      {"total", w.alpha * seg + w.beta * kp + w.gamma * geom + w.delta * (rot + w.mu * t) + v[7] / W}};
  size_t i = 8;
  for (const auto& [k, x] : extra.values) g.values[k] = v[i++] / W;  // each rank's mean: their average
  for (const char* k : {"seg", "kp", "geom", "t", "rot", "total"})
    if (!std::isfinite(g.values.at(k))) {
      g.first_non_finite = k;
      break;
    }
  for (const auto& [k, x] : extra.values)
    if (g.first_non_finite.empty() && !std::isfinite(g.values.at(k))) g.first_non_finite = k;
  if (g.bad_ranks > 0 && g.first_non_finite.empty()) g.first_non_finite = "total";
  return g;
}

// This rank's loss to back-propagate: the average over ranks of these surrogates is the global-batch total
// alpha seg + beta kp + gamma geom + delta (rot + mu t), so GradientReducer's mean gives its gradient.
Tensor surrogate_loss(const LossTerms& t, const LossWeights& w, int world_size, int64_t objects,
                      int64_t global_objects) {
  const double W = world_size;
  const double rot_w =
      global_objects > 0 ? W * static_cast<double>(objects) / static_cast<double>(global_objects) : 0.0;
  return add(add(add(mul(t.seg, w.alpha), mul(t.kp, W * w.beta)), mul(t.geom, W * w.gamma)),
             mul(add(mul(t.rot, rot_w), mul(t.t, W * w.mu)), w.delta));
}

uint64_t fnv1a(const std::string& s) {
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) h = (h ^ c) * 1099511628211ull;
  return h;
}

// Every rank must train the same config from the same checkpoint: rank 0's (config hash, resumed step) go
// out and every rank compares; a mismatch throws on every rank.
void check_ranks_agree(const Distributed& dist, const model::Config& cfg, int64_t resumed_step) {
  uint64_t mine[2] = {fnv1a(model::config_to_yaml(cfg)), static_cast<uint64_t>(resumed_step)};
  uint64_t root[2] = {mine[0], mine[1]};
  dist.broadcast_bytes(root, sizeof(root));
  const bool cfg_differs = dist.any(root[0] != mine[0]);
  const bool step_differs = dist.any(root[1] != mine[1]);
  KG_CHECK(!cfg_differs, "data-parallel run: the config differs between the processes (rank ", dist.rank(),
           "'s merged config is ", root[0] == mine[0] ? "the same as" : "not",
           " rank 0's); every machine needs "
           "the same config file, --set options and build");
  KG_CHECK(!step_differs,
           "data-parallel run: the processes resume from different checkpoints (rank 0 at step ",
           static_cast<int64_t>(root[1]), ", rank ", dist.rank(), " at step ", resumed_step,
           "); the run directory must be the same (shared) on every machine");
}

// "validation at step 600 on 'val' (144 instances): ADD-S AUC 56.10, ADD(S) AUC 28.30, 10 missed; median
// translation error 2.90 cm, rotation 99.6 deg; pred yaw spread 4.2 of true 101.3 deg"
std::string validation_line(const ValidationResult& v, int64_t step, const std::string& split) {
  auto num = [](double x, const char* fmt) {
    if (!std::isfinite(x)) return std::string("n/a");
    char b[32];
    std::snprintf(b, sizeof(b), fmt, x);
    return std::string(b);
  };
  char buf[400];
  std::snprintf(
      buf, sizeof(buf),
      "validation at step %lld on '%s' (%lld instances): ADD-S AUC %.2f, ADD(S) AUC %.2f, %lld missed; "
      "segmentation mIoU %s %%; median translation error %s cm, rotation %s deg; pred yaw spread %s of "
      "true %s deg%s",
      static_cast<long long>(step), split.c_str(), static_cast<long long>(v.instances), v.adds_auc,
      v.addsym_auc, static_cast<long long>(v.missed), num(v.seg_miou_pct, "%.1f").c_str(),
      num(v.median_t_cm, "%.2f").c_str(), num(v.median_r_deg, "%.1f").c_str(),
      num(v.pred_yaw_spread_deg, "%.1f").c_str(), num(v.true_yaw_spread_deg, "%.1f").c_str(),
      std::isfinite(v.crop_r_deg)
          ? ("; encoder on ground-truth crops " + num(v.crop_r_deg, "%.1f") + " deg").c_str()
          : "");
  return buf;
}

nlohmann::json validation_json(const ValidationResult& v) {
  return {{"adds_auc", v.adds_auc},
          {"addsym_auc", v.addsym_auc},
          {"add_auc", v.add_auc},
          {"adds_2cm", v.adds_2cm},
          {"instances", v.instances},
          {"missed", v.missed},
          // NaN (no found instance) is written as null.
          {"median_t_cm", v.median_t_cm},
          {"median_r_deg", v.median_r_deg},
          {"pred_yaw_spread_deg", v.pred_yaw_spread_deg},
          {"true_yaw_spread_deg", v.true_yaw_spread_deg},
          {"median_yaw_err_deg", v.median_yaw_err_deg},
          {"median_r_shape_deg", v.median_r_shape_deg},
          {"crop_r_deg", v.crop_r_deg},
          {"kp_offset_cm", v.kp_offset_cm},
          {"seg_accuracy_pct", v.seg_accuracy_pct},
          {"seg_miou_pct", v.seg_miou_pct},
          {"classes", v.classes}};
}

}  // namespace

void request_stop() { g_stop = 1; }
bool stop_requested() { return g_stop != 0; }
void clear_stop_request() {
  g_stop = 0;
  g_stop_signal = 0;
}
int stop_signal() { return g_stop ? static_cast<int>(g_stop_signal) : 0; }

const char* train_status_name(TrainStatus s) {
  switch (s) {
    case TrainStatus::completed: return "completed";
    case TrainStatus::stopped: return "stopped";
    case TrainStatus::interrupted: return "interrupted";
    case TrainStatus::non_finite: return "non_finite";
  }
  return "?";
}

int train_exit_code(TrainStatus s) {
  switch (s) {
    case TrainStatus::completed:
    case TrainStatus::stopped: return 0;
    case TrainStatus::interrupted: return 130;
    case TrainStatus::non_finite: return 3;
  }
  return 1;
}

int train_exit_code(TrainStatus s, int signal) {
  if (s == TrainStatus::interrupted && signal > 0) return 128 + signal;
  return train_exit_code(s);
}

Trainer::Trainer(model::Config cfg, fs::path run_dir, TrainerOptions opt)
    : cfg_(std::move(cfg)), run_dir_(std::move(run_dir)), opt_(std::move(opt)) {
  model::validate_config(cfg_);
  KG_CHECK(!run_dir_.empty(), "Trainer: empty run directory");
  if (opt_.dist) {
    opt_.rank = opt_.dist->rank();
    opt_.world_size = opt_.dist->world_size();
  }
  KG_CHECK(opt_.world_size >= 1 && opt_.rank >= 0 && opt_.rank < opt_.world_size, "Trainer: rank ", opt_.rank,
           " outside [0, world_size = ", opt_.world_size, ")");
  KG_CHECK(opt_.world_size == 1 || opt_.dist, "Trainer: world_size ", opt_.world_size,
           " needs TrainerOptions::dist (the process group)");
  KG_CHECK(cfg_.train.batch_size % opt_.world_size == 0, "train.batch_size = ", cfg_.train.batch_size,
           " is the global batch of all ", opt_.world_size, " processes and must be divisible by ",
           opt_.world_size, " (each process takes train.batch_size / ", opt_.world_size, " frames)");
}

Trainer::~Trainer() = default;

// One call of run(): everything it builds (data, network, optimiser, outputs) and its stages, in the order
// run() takes them: restore() a checkpoint, build() the rest, then per batch train_step() and per epoch
// end_epoch(). Members are declared in the order they are built, so they are destroyed in reverse (the
// concurrent crop stream before the crops and the network it trains).
struct Trainer::State {
  Trainer& tr;
  const model::Config& cfg;
  const model::TrainConfig& t;
  const TrainerOptions& opt;
  const uint64_t seed;
  const bool main_rank;
  // The process group when there is more than one process; every data-parallel step is under `if (dist)` so
  // that a one-process run stays bit-identical.
  const Distributed* dist;
  const double t_start;

  std::optional<model::Checkpoint> ck;
  nlohmann::json extra = nlohmann::json::object();  // the checkpoint's state.extra
  std::shared_ptr<const data::YcbVideoDataset> ds;
  uint64_t data_seed = 0;
  std::optional<data::DataLoader> loader;
  int64_t steps_per_epoch = 0, total_steps = 0, max_steps = 0;
  std::vector<std::pair<std::string, Generator*>> dropouts;
  std::optional<ModelPointTable> table;  // model points of every class (the pose losses)
  std::vector<data::ObjectCrop> crops;   // ground-truth crops of the training split (train.object_crops)
  std::vector<NamedParameter> params;
  std::optional<OptimizerSetup> os;
  std::vector<data::ObjectCrop> val_crops;  // the validation split's (the encoder's own rotation error)
  std::vector<CropPretrainRecord> pretrain;
  std::unique_ptr<ConcurrentCropStream> crop_stream;
  std::optional<ThreadScope> network_threads;
  std::unique_ptr<GradientReducer> reducer;
  // Outputs (rank 0 only).
  std::unique_ptr<model::CheckpointManager> ckpts;
  std::unique_ptr<JsonlWriter> metrics;
  std::unique_ptr<TensorBoardWriter> tb;
  std::unique_ptr<ProgressBar> bar;

  TrainResult res;
  int64_t step = 0, epoch = 0, batch_in_epoch = 0, best_step = -1;
  double best = -1;
  // Throughput of the logged interval.
  double interval_start = 0, last_sps = 0;
  int64_t interval_samples = 0;

  State(Trainer& trainer, const Distributed* group)
      : tr(trainer),
        cfg(trainer.cfg_),
        t(trainer.cfg_.train),
        opt(trainer.opt_),
        seed(static_cast<uint64_t>(trainer.cfg_.train.seed)),
        main_rank(trainer.opt_.rank == 0),
        dist(group),
        t_start(now_seconds()) {}

  nn::kgpose::KGposeNet& net() { return *tr.net_; }

  /// Reads the checkpoint to resume from (if any) and checks it was written by as many processes.
  void read_checkpoint() {
    if (opt.resume.empty()) return;
    ck = model::load_checkpoint(opt.resume);
    extra = ck->state.extra;
    const int64_t ck_world = extra.value("world_size", int64_t(1));  // older checkpoints: one process
    KG_CHECK(ck_world == opt.world_size, "resume from ", opt.resume.string(),
             ": the checkpoint was written by ", ck_world, " process(es) (world_size ", ck_world,
             "), this run has ", opt.world_size, "; resume with the same number of processes (mpirun -np ",
             ck_world, ")");
  }

  /// Data, network, model points, crops, optimiser and schedule.
  void build() {
    // The data seed is taken from the checkpoint so that a resumed run keeps its streams.
    ds = std::make_shared<const data::YcbVideoDataset>(
        model::dataset_options(cfg, cfg.data.train_split, true));
    data_seed = Generator::derive(seed, {model::kDataStream}).next_u64();
    if (ck && extra.contains("data_seed")) data_seed = extra["data_seed"].get<uint64_t>();
    loader.emplace(ds, loader_options(cfg, data_seed, opt.rank, opt.world_size));
    steps_per_epoch = loader->num_batches();
    KG_CHECK(steps_per_epoch >= 1, "training split '", cfg.data.train_split, "' of ", cfg.data.root, " has ",
             ds->size(), " frames: fewer than one batch (train.batch_size = ", t.batch_size, ", ",
             opt.world_size, " process(es))");
    total_steps = t.epochs * steps_per_epoch;
    max_steps = t.max_steps > 0 ? t.max_steps : std::numeric_limits<int64_t>::max();

    tr.net_ = model::initial_network(cfg, *ds);
    tr.net_->train();
    dropouts = dropout_streams(net());
    table.emplace(model_point_table(*ds, cfg.model.n_classes, cfg.data.n_model_points, seed));
    if (t.object_crops > 0) {
      const double c0 = now_seconds();
      crops = data::extract_object_crops(*ds, {}, Generator::derive(seed, {model::kCropStream}).next_u64());
      int64_t crop_points = 0;
      for (const data::ObjectCrop& c : crops) crop_points += c.size();
      if (main_rank)
        std::cout << "object crops: " << crops.size() << " instances of " << ds->size()
                  << " training frames, "
                  << crop_points / std::max<int64_t>(1, static_cast<int64_t>(crops.size()))
                  << " points each on average (" << now_seconds() - c0 << " s)" << std::endl;
    }
    params = net().named_parameters();
    os.emplace(make_optimizer_setup(t, params, total_steps));
  }

  /// Weights, optimiser, schedule, dropout streams and counters from the checkpoint being resumed.
  void restore() {
    if (!ck) return;
    const std::string src = opt.resume.string();
    KG_CHECK(extra.value("steps_per_epoch", steps_per_epoch) == steps_per_epoch, "resume from ", src,
             ": the checkpoint was written with ", extra.value("steps_per_epoch", int64_t(0)),
             " steps per epoch, the training split now gives ", steps_per_epoch,
             " (data.root, data.train_split or train.batch_size changed)");
    model::check_finite_tensors(ck->model, (opt.resume / "model.safetensors").string());
    net().load_state_dict(ck->model, true, (opt.resume / "model.safetensors").string());
    os->optimizer->load_state(ck->optimizer, ck->optimizer_meta);
    if (os->schedule) {
      KG_CHECK(!ck->state.scheduler.is_null(), "resume from ", src,
               ": the checkpoint has no one-cycle state but train.schedule is one_cycle");
      os->schedule->load_state(ck->state.scheduler);
    }
    for (const auto& [name, gen] : dropouts) {
      auto it = ck->state.rngs.find("dropout." + name);
      if (it != ck->state.rngs.end()) *gen = Generator::from_string(it->second);
    }
    step = ck->state.step;
    epoch = ck->state.epoch;
    batch_in_epoch = extra.value("batch_in_epoch", int64_t(0));
    best = extra.value("best_adds_auc", -1.0);
    best_step = extra.value("best_step", int64_t(-1));
    res.last_checkpoint = opt.resume;
  }

  /// The object encoder's crop stream: validation crops, stage one (a new run only: a checkpoint has it in
  /// its weights; rank 0 alone, the broadcast gives the others its weights) and the concurrent stream
  /// (train.object_crop_threads: its own thread and compute threads from here on, the network the rest).
  void start_crop_stream() {
    if (net().object_encoder && main_rank && opt.validate) {
      const data::YcbVideoDataset vds(model::dataset_options(cfg, cfg.eval.split, false));
      val_crops =
          data::extract_object_crops(vds, {}, Generator::derive(seed, {model::kCropStream, 1}).next_u64());
    }
    if (!ck && main_rank && t.object_crop_pretrain_steps > 0) {
      pretrain = pretrain_object_encoder(
          *net().object_encoder, crops, *table, cfg,
          Generator::derive(seed, {model::kCropStream, 0}).next_u64(), 500, [&](const CropPretrainRecord& r) {
            std::cout << "object encoder on crops: step " << r.step << "/" << t.object_crop_pretrain_steps
                      << " rot " << r.rot << " t " << r.t << " (" << r.seconds << " s)";
            if (!val_crops.empty() && (r.step % 2000 == 0 || r.step == t.object_crop_pretrain_steps))
              std::cout << "; on the validation crops "
                        << crop_rotation_error(*net().object_encoder, val_crops, cfg.data.symmetric_ids)
                        << " deg";
            std::cout << std::endl;
          });
    }
    if (t.object_crop_threads > 0 && net().object_encoder && dist) {
      if (main_rank)
        std::cout << "object crops: train.object_crop_threads runs in one process only; with "
                  << opt.world_size << " processes the crops run inside each step (" << t.object_crops
                  << " per step and process)" << std::endl;
    } else if (t.object_crop_threads > 0 && net().object_encoder) {
      const int crop_threads = static_cast<int>(t.object_crop_threads);
      crop_stream = std::make_unique<ConcurrentCropStream>(
          *net().object_encoder, std::move(crops), *table, cfg,
          Generator::derive(seed, {model::kCropStream, 2}).next_u64(), crop_threads);
      network_threads.emplace(std::max(1, num_threads() - crop_threads));
      if (main_rank)
        std::cout << "object crops: a stream of its own beside the network's steps (" << crop_threads << " + "
                  << num_threads() << " compute threads)" << std::endl;
    }
  }

  /// Rank 0's weights to every rank, the gradient reducer, the after_build hook, then rank 0's outputs.
  void open_outputs() {
    if (dist) {
      dist->broadcast_module(net());  // every rank starts from rank 0's weights and buffers
      reducer = std::make_unique<GradientReducer>(*dist, params);
    }
    if (opt.after_build) opt.after_build(net());
    if (main_rank) {
      fs::create_directories(tr.run_dir_);
      write_text_atomically(tr.run_dir_ / "config.yaml", model::config_to_yaml(cfg));
      ckpts = std::make_unique<model::CheckpointManager>(tr.run_dir_, t.keep_last);
      // A resumed run rewrites what followed its checkpoint; a new one (also after a run killed before its
      // first checkpoint) starts the file afresh.
      truncate_metrics(tr.run_dir_ / "metrics.jsonl", ck ? step : -1);
      metrics = std::make_unique<JsonlWriter>(tr.run_dir_ / "metrics.jsonl");
      tb = std::make_unique<TensorBoardWriter>(tr.run_dir_ / "tb");
      for (const CropPretrainRecord& r : pretrain)
        // "step" 0: before the network's first step (a resume keeps the records of steps up to its own).
        metrics->write({{"type", "crop_pretrain"},
                        {"step", 0},
                        {"crop_step", r.step},
                        {"loss", {{"crop_rot", r.rot}, {"crop_t", r.t}}},
                        {"seconds", r.seconds}});
    }
    // Off a terminal the bar prints a line every log_every steps.
    if (main_rank && opt.progress)
      bar = std::make_unique<ProgressBar>(std::min(total_steps, max_steps), *opt.progress, opt.progress_tty,
                                          t.log_every);
  }

  /// The network's copy of the encoder takes the concurrent stream's weights before it is validated or saved.
  void sync_crop_stream() {
    if (crop_stream) crop_stream->sync_into(*net().object_encoder);
  }

  void write_crop_stream_records() {
    if (!crop_stream || !metrics) return;
    for (const CropPretrainRecord& r : crop_stream->take_records())
      metrics->write({{"type", "crop_stream"},
                      {"step", step},
                      {"crop_step", r.step},
                      {"loss", {{"crop_rot", r.rot}, {"crop_t", r.t}}},
                      {"seconds", r.seconds}});
  }

  /// A step checkpoint that continues at (next_epoch, next_batch); rank 0 only.
  void save(int64_t next_epoch, int64_t next_batch, bool sync = true) {
    if (!main_rank) return;
    if (sync) sync_crop_stream();
    model::Checkpoint c;
    c.model = net().state_dict();
    c.optimizer = os->optimizer->state_tensors();
    c.optimizer_meta = os->optimizer->state_metadata();
    c.state.step = step;
    c.state.epoch = next_epoch;
    c.state.scheduler = os->schedule ? os->schedule->state() : nlohmann::json();
    for (const auto& [name, gen] : dropouts) c.state.rngs["dropout." + name] = gen->to_string();
    c.state.config_yaml = model::config_to_yaml(cfg);
    c.state.extra = {
        {"data_seed", data_seed},      {"batch_in_epoch", next_batch}, {"steps_per_epoch", steps_per_epoch},
        {"total_steps", total_steps},  {"best_adds_auc", best},        {"best_step", best_step},
        {"world_size", opt.world_size}};
    res.last_checkpoint = ckpts->save(c);
  }

  TrainResult finish(TrainStatus s, std::string msg) {
    if (crop_stream) {
      crop_stream->stop();  // rethrows its error; the checkpoints have its last weights
      write_crop_stream_records();
      if (main_rank) msg += "; " + std::to_string(crop_stream->steps()) + " concurrent crop steps";
    }
    if (bar) bar->finish();
    res.status = s;
    res.step = step;
    res.epoch = epoch;
    res.message = std::move(msg);
    res.best_adds_auc = best;
    if (s == TrainStatus::interrupted) res.stop_signal = stop_signal();
    return res;
  }

  /// A run that cannot read its data stops: an epoch without a single batch, or more than half of the
  /// training frames unreadable (the loader substitutes a bad frame, which hides a broken dataset otherwise).
  void check_data_readable(int64_t epoch_steps, int64_t expected_steps) {
    const std::vector<std::string> bad = loader->bad_frame_messages();
    const size_t frames = ds->size();
    if ((epoch_steps > 0 || expected_steps <= 0) && bad.size() * 2 <= frames) return;
    std::string examples;
    for (size_t i = 0; i < bad.size() && i < 3; ++i) examples += "\n  " + bad[i];
    KG_FAIL(bad.size(), " of the ", frames, " frames of the training split '", cfg.data.train_split, "' of ",
            cfg.data.root, " failed to load (", loader->bad_frame_count(), " failed loads; epoch ", epoch,
            " gave ", epoch_steps, " of ", expected_steps,
            " steps): training stopped, no checkpoint written for this epoch. ",
            bad.empty() ? std::string("") : "First errors:" + examples);
  }

  std::string where() const {
    return "step " + std::to_string(step) + " (epoch " + std::to_string(epoch) + ")";
  }

  /// One optimiser step on `batch` (loader wait started at t_wait), its logging and the stop conditions after
  /// it. Returns the run's result when the run ends here.
  std::optional<TrainResult> train_step(const data::Batch& batch, const LossWeights& w, double t_wait) {
    const double t0 = now_seconds();
    ++batch_in_epoch;
    if (opt.before_step) opt.before_step(step + 1, net());
    for (size_t j = 0; j < dropouts.size(); ++j) {
      const uint64_t s1 = static_cast<uint64_t>(step + 1);
      *dropouts[j].second =
          opt.rank == 0
              ? Generator::derive(seed, {model::kDropoutStream, s1, j})
              : Generator::derive(seed, {model::kDropoutStream, s1, j, static_cast<uint64_t>(opt.rank)});
    }

    const model::BatchTensors bt = model::batch_to_tensors(batch);
    os->optimizer->zero_grad();
    const nn::kgpose::KGposeOutputs out = net().forward(bt.inputs);
    LossTerms terms;
    int64_t objects = 0;  // object instances of this rank's share (the rotation loss averages over them)
    {
      const LossInputs li =
          make_loss_inputs(out, bt.targets, *table, cfg.data.symmetric_ids, cfg.train.rot_candidates);
      objects = li.R_pred.defined() ? li.R_pred.size(0) : 0;
      terms = compute_losses(li, w);
    }
    ExtraLosses more;
    if (!crops.empty() && !crop_stream) {
      // Each rank its own crops: the gradients are averaged over the ranks with the rest.
      Generator cg = Generator::derive(
          seed, {model::kCropStream, static_cast<uint64_t>(step + 1), static_cast<uint64_t>(opt.rank)});
      const data::CropBatch cb =
          data::sample_object_crops(crops, t.object_crops, t.object_crop_points, cg, t.object_crop_cut);
      const Tensor crop =
          object_crop_loss(*net().object_encoder, cb, *table, cfg.data.symmetric_ids, w.mu, more.values);
      more.add_weighted(mul(crop, t.object_crop_weight));
    }
    if (out.pixel_seg_logits.defined()) {
      KG_CHECK(bt.targets.pixel_labels.defined(), "model.pixel_seg_head: the batch has no label image");
      const Tensor px = focal_loss(out.pixel_seg_logits, bt.targets.pixel_labels, w.focal_gamma,
                                   w.focal_detach_weight, w.seg_class_balance);
      more.values["pixel_seg"] = px.item();
      more.add_weighted(mul(px, t.pixel_seg_weight));
    }
    if (more.total.defined()) terms.total = add(terms.total, more.total);
    std::optional<GlobalLosses> global;
    if (dist) global = reduce_losses(*dist, terms, objects, w, more);
    double t1 = now_seconds();
    std::string bad = global ? global->first_non_finite : terms.first_non_finite();
    if (bad.empty() && !global) bad = more.first_non_finite();
    if (!bad.empty()) return non_finite_stop(bad, global, more, terms);
    if (metrics && t.grad_norm_every > 0 && (step + 1) % t.grad_norm_every == 0) {
      // This rank's terms, each on its own; the step's timing below leaves the diagnostic out.
      metrics->write({{"type", "grad_norms"},
                      {"step", step + 1},
                      {"epoch", epoch},
                      {"norms", term_gradient_norms(terms, w, params)}});
      t1 = now_seconds();
    }
    if (dist) {
      Tensor surrogate = surrogate_loss(terms, w, opt.world_size, objects, global->objects);
      if (more.total.defined()) surrogate = add(surrogate, more.total);
      surrogate.backward();
      reducer->all_reduce_mean();
    } else {
      terms.total.backward();
    }
    if (opt.after_backward) opt.after_backward(params);
    const double t2 = now_seconds();
    const double lr = os->optimizer->groups().front().lr;  // the lr this update used
    os->optimizer->step();
    os->schedule_step();
    ++step;
    // Past the schedule's peak the concurrent crop stream anneals with it (its lr is constant before).
    if (crop_stream && os->schedule &&
        static_cast<double>(step) >= t.pct_start * static_cast<double>(total_steps))
      crop_stream->set_lr_scale(os->optimizer->groups().front().lr / t.lr);
    const double t3 = now_seconds();
    // Seconds of this step: waiting for the loader, forward + losses, backward, optimiser.
    const nlohmann::json timing = {
        {"data", t0 - t_wait}, {"forward", t1 - t0}, {"backward", t2 - t1}, {"optimizer", t3 - t2}};
    interval_samples += batch.size * opt.world_size;
    res.last_losses = global ? global->values : terms.values();
    if (!global)
      for (const auto& [k, v] : more.values) res.last_losses[k] = v;
    log_step(lr, timing);
    if (opt.after_step) opt.after_step(step, res.last_losses);
    return stop_after_step();
  }

  /// The result of a step whose loss term `bad` is not finite: stopped without saving.
  TrainResult non_finite_stop(const std::string& bad, const std::optional<GlobalLosses>& global,
                              const ExtraLosses& more, const LossTerms& terms) {
    const double v = global                   ? global->values.at(bad)
                     : more.values.count(bad) ? more.values.at(bad)
                     : bad == "extra"         ? more.total_value
                                              : terms.values().at(bad);
    std::ostringstream m;
    m << "non-finite loss at step " << step + 1 << " (epoch " << epoch << ", batch " << batch_in_epoch
      << "): term '" << bad << "' = " << v;
    if (global) m << " (non-finite on " << global->bad_ranks << " of " << opt.world_size << " processes)";
    m << "; training stopped without saving; ";
    if (res.last_checkpoint.empty())
      m << "no checkpoint had been written yet";
    else
      m << "the last good checkpoint is " << res.last_checkpoint.string();
    if (metrics)
      metrics->write({{"type", "error"}, {"step", step + 1}, {"epoch", epoch}, {"message", m.str()}});
    return finish(TrainStatus::non_finite, m.str());
  }

  /// The metrics record and TensorBoard scalars every log_every steps, and the progress bar.
  void log_step(double lr, const nlohmann::json& timing) {
    if (main_rank && step % t.log_every == 0) {
      const double now = now_seconds();
      const double sps = static_cast<double>(interval_samples) / std::max(1e-9, now - interval_start);
      nlohmann::json loss = nlohmann::json::object();
      std::map<std::string, double> scalars = {{"train/lr", lr}, {"train/samples_per_s", sps}};
      for (const auto& [k, v] : res.last_losses) {
        loss[k] = v;
        scalars["train/loss_" + k] = v;
      }
      metrics->write({{"type", "train"},
                      {"step", step},
                      {"epoch", epoch},
                      {"batch", batch_in_epoch},
                      {"lr", lr},
                      {"samples_per_s", sps},
                      {"time", unix_time()},
                      {"loss", loss},
                      {"seconds", timing}});
      tb->add_scalars(scalars, step);
      write_crop_stream_records();
      interval_start = now;
      interval_samples = 0;
      last_sps = sps;
    }
    if (bar) {
      // Every step (the bar throttles itself); samples/s of the last logged interval, or of the current one
      // before the first record.
      const double sps = last_sps > 0 ? last_sps
                                      : static_cast<double>(interval_samples) /
                                            std::max(1e-9, now_seconds() - interval_start);
      static const std::vector<std::string> order = {"total", "seg", "kp", "geom", "t", "rot"};
      std::vector<std::pair<std::string, double>> shown;
      for (const auto& k : order) shown.emplace_back(k, res.last_losses.at(k));
      bar->update(step, epoch, shown, lr, sps);
    }
  }

  /// Stop conditions after a step: a signal, train.max_steps, train.max_minutes (the first and the last can
  /// differ between ranks and are agreed, so every rank leaves after the same step); else the periodic
  /// checkpoint. Returns the run's result when it ends here.
  std::optional<TrainResult> stop_after_step() {
    bool stop_now = stop_requested();
    bool out_of_time = t.max_minutes > 0 && now_seconds() - t_start >= t.max_minutes * 60.0;
    if (dist) {
      double flags[2] = {stop_now ? 1.0 : 0.0, out_of_time ? 1.0 : 0.0};
      dist->all_reduce_max(flags, 2);
      stop_now = flags[0] > 0;
      out_of_time = flags[1] > 0;
    }
    if (stop_now) {
      save(epoch, batch_in_epoch);
      return finish(TrainStatus::interrupted, "interrupted at " + where() + "; checkpoint " +
                                                  res.last_checkpoint.string() +
                                                  " (resume with --resume auto)");
    }
    if (step >= max_steps) {
      save(epoch, batch_in_epoch);
      return finish(TrainStatus::stopped, "train.max_steps = " + std::to_string(t.max_steps) +
                                              " reached at " + where() + "; checkpoint " +
                                              res.last_checkpoint.string());
    }
    if (out_of_time) {
      save(epoch, batch_in_epoch);
      return finish(TrainStatus::stopped, "train.max_minutes = " + fmt(t.max_minutes) + " reached at " +
                                              where() + "; checkpoint " + res.last_checkpoint.string());
    }
    if (t.checkpoint_every > 0 && step % t.checkpoint_every == 0 && batch_in_epoch < steps_per_epoch)
      save(epoch, batch_in_epoch);
    return std::nullopt;
  }

  /// Rank 0's validation of the network after `epoch` (precise BN first when asked); returns whether it is
  /// the best so far (then `best` and `best_step` are updated).
  bool validate() {
    if (t.precise_bn_batches > 0) {
      // The running statistics (RandLA-Net's are ~the last batch's: momentum 0.99) re-estimated over many
      // batches; the validated and checkpointed network carries them (docs/decisions.md, "Precise BN").
      const model::PreciseBnResult pb = model::recalibrate_batch_norm(
          net(), cfg, cfg.data.train_split, t.precise_bn_batches,
          Generator::derive(seed, {model::kPreciseBnStream, static_cast<uint64_t>(epoch)}).next_u64());
      if (metrics)
        metrics->write({{"type", "precise_bn"},
                        {"step", step},
                        {"epoch", epoch},
                        {"batches", pb.batches},
                        {"frames", pb.frames},
                        {"skipped", pb.skipped},
                        {"seconds", pb.seconds},
                        {"time", unix_time()}});
    }
    ValidationResult v = opt.validate(net(), cfg);
    if (!val_crops.empty())
      v.crop_r_deg = crop_rotation_error(*net().object_encoder, val_crops, cfg.data.symmetric_ids);
    res.last_validation = v;
    if (bar) bar->note(validation_line(v, step, cfg.eval.split));
    bool improved = false;
    if (v.adds_auc > best) {
      best = v.adds_auc;
      best_step = step;
      improved = true;
    }
    nlohmann::json rec = {{"type", "val"}, {"step", step}, {"epoch", epoch}, {"time", unix_time()}};
    rec.update(validation_json(v));
    if (crop_stream) rec["crop_steps"] = crop_stream->steps();
    metrics->write(rec);
    tb->add_scalars({{"val/adds_auc", v.adds_auc},
                     {"val/addsym_auc", v.addsym_auc},
                     {"val/add_auc", v.add_auc},
                     {"val/adds_2cm", v.adds_2cm}},
                    step);
    return improved;
  }

  /// End of an epoch: validation (it decides `best`; rank 0 alone, BatchNorm in eval mode so no collective
  /// inside, the others wait), then the epoch checkpoint. Returns the run's result when a stop was requested.
  std::optional<TrainResult> end_epoch() {
    batch_in_epoch = 0;
    const bool last_epoch = epoch + 1 == t.epochs;
    const int64_t every = cfg.eval.every_epochs;
    sync_crop_stream();  // the validated weights are the saved ones (save below without a new sync)
    bool improved = false;
    if (opt.validate && main_rank && (last_epoch || (every > 0 && (epoch + 1) % every == 0)))
      improved = validate();
    save(epoch + 1, 0, /*sync=*/false);
    if (improved && main_rank) ckpts->mark_best(res.last_checkpoint);
    bool stop_now = stop_requested();
    if (dist) {
      dist->idle_barrier();  // the other ranks sleep while rank 0 validates and writes
      stop_now = dist->any(stop_now);
    }
    if (!stop_now) return std::nullopt;
    ++epoch;
    return finish(TrainStatus::interrupted, "interrupted at the end of epoch " + std::to_string(epoch - 1) +
                                                "; checkpoint " + res.last_checkpoint.string());
  }
};

TrainResult Trainer::run() {
  const model::TrainConfig& t = cfg_.train;
  const Distributed* dist = opt_.world_size > 1 ? opt_.dist : nullptr;
  ThreadScope threads(t.deterministic ? 1 : static_cast<int>(t.num_threads));
  clear_stop_request();
  SigintScope sigint(opt_.handle_sigint, dist != nullptr);
  std::optional<SyncBatchNormScope> sync_bn;  // destroyed after the run's state, before net_

  State st(*this, dist);
  st.read_checkpoint();
  if (dist) check_ranks_agree(*dist, cfg_, st.ck ? st.ck->state.step : -1);
  st.build();
  if (dist) sync_bn.emplace(*dist, *net_, t.sync_bn);
  st.restore();
  st.start_crop_stream();
  st.open_outputs();
  if (st.step >= st.max_steps)
    return st.finish(TrainStatus::stopped,
                     "already at step " + std::to_string(st.step) + " >= train.max_steps");

  st.interval_start = now_seconds();
  for (; st.epoch < t.epochs; ++st.epoch) {
    st.loader->start_epoch(st.epoch);
    for (int64_t k = 0; k < st.batch_in_epoch;
         ++k)  // batches the checkpoint had consumed (deterministic order)
      KG_CHECK(st.loader->next().has_value(), "resume: epoch ", st.epoch, " has fewer than ",
               st.batch_in_epoch, " batches");
    const LossWeights w = loss_weights(t, st.epoch);
    const int64_t epoch_first_step = st.step, epoch_expected_steps = st.steps_per_epoch - st.batch_in_epoch;
    double t_wait = now_seconds();
    while (auto batch = st.loader->next()) {
      if (std::optional<TrainResult> done = st.train_step(*batch, w, t_wait)) return *done;
      t_wait = now_seconds();
    }
    st.check_data_readable(st.step - epoch_first_step, epoch_expected_steps);
    if (std::optional<TrainResult> done = st.end_epoch()) return *done;
  }
  return st.finish(TrainStatus::completed, "finished " + std::to_string(t.epochs) + " epochs (" +
                                               std::to_string(st.step) + " steps); checkpoint " +
                                               st.res.last_checkpoint.string());
}

}  // namespace kg::train

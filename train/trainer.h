// Trainer: the epoch/step loop of kgpose_train (seeding, data, network, AdamW + one-cycle, losses, logging,
// checkpoints, validation, exact resume, Ctrl-C). Validation itself is a callback (kg_train cannot depend on
// kg_eval; train_main.cpp wires eval::evaluate_model into it).
//
// Run directory layout:
//   <run>/config.yaml          the merged config (config_to_yaml), written atomically at start
//   <run>/metrics.jsonl        one record per logged step ("type": "train": step, epoch, batch, lr,
//   samples_per_s,
//                              loss.{seg,kp,geom,t,rot,total}, seconds.{data,forward,backward,optimizer} of
//                              that step), per validation ("type": "val": validation_json of
//                              ValidationResult) and for a non-finite stop ("type": "error")
//   <run>/tb/                  TensorBoard scalars (train/<term>, train/lr, train/samples_per_s,
//   val/<metric>) <run>/checkpoints/step-NNNNNNNNN/, checkpoints/best/   (model/checkpoint.h)
//
// Random streams (all from train.seed; design.md: no hidden RNG):
//   model init  Generator::derive(seed, {kInitStream})  -> make_net (each Dropout draws its own seed from it)
//   data        Generator::derive(seed, {kDataStream}).next_u64() = the DataLoader seed: epoch order and
//   every
//               sample's point sampling / augmentation (Generator::derive(data_seed, {epoch, slot, attempt}))
//   dropout     before step s, dropout module j gets Generator::derive(seed, {kDropoutStream, s, j}), so a
//   step's
//               masks depend only on (seed, s, j) and a resumed run draws the same masks
//               (rank r > 0 of a data-parallel run: derive(seed, {kDropoutStream, s, j, r}), so ranks differ)
//   precise BN  before the validation after epoch e: Generator::derive(seed, {kPreciseBnStream,
//   e}).next_u64()
//               seeds recalibrate_batch_norm's choice of frames (train.precise_bn_batches > 0)
// The checkpoint stores the data seed, the epoch and the number of batches of that epoch already consumed
// (state.extra) and the dropout streams (state.rngs); resuming restarts the epoch's loader and skips the
// consumed batches, so in deterministic mode a resumed run repeats the uninterrupted one bit for bit.
//
// Data-parallel training (TrainerOptions::dist with world_size W > 1, e.g. `mpirun -np W kgpose_train`):
// - train.batch_size is the GLOBAL batch; each rank takes batch_size / W (not divisible: kg::Error naming the
//   key). The loader shards every epoch's permutation (the same on every rank) so that global step k sees the
//   frames (and per-sample randomness) of step k of a one-process run with the same batch.
// - rank 0's weights are broadcast after building/restoring; gradients are averaged with GradientReducer
//   after backward (core/autograd has no per-parameter hook, so the buckets go after backward, not during);
//   BatchNorm is synchronised over the ranks when train.sync_bn (SyncBatchNormScope on the network).
// - Each rank back-propagates a local surrogate of the global loss whose average over ranks is exactly the
//   one-process loss of the global batch (seg is a mean over points; kp, geom and t are sums over samples,
//   scaled by W; rot is a mean over objects, weighted by this rank's share of them). The logged terms are the
//   global-batch values (one all-reduce per step), i.e. what a one-process run would log.
// - Stops (Ctrl-C / SIGINT or SIGUSR1 on any rank, train.max_minutes, a non-finite loss on any rank) are
//   agreed with all-reduces, so every rank stops after the same step. Only rank 0 prints the progress bar,
//   writes config.yaml, metrics.jsonl, TensorBoard and checkpoints, and validates (the others wait in
//   Distributed::idle_barrier; evaluation runs BatchNorm in eval mode, so it calls no collective).
// - The checkpoint records world_size; resuming it with another number of processes is an error naming both.
//   Every rank reads the same checkpoint directory (shared storage or the same path on every machine).
// With W = 1 (or dist == nullptr) none of this runs and results are bit-identical to a run without MPI.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <ostream>
#include <string>

#include <nlohmann/json.hpp>

#include "model/config.h"
#include "model/net_factory.h"
#include "nn/kgpose/kgpose_net.h"
#include "train/optimizer.h"

namespace kg::train {

class Distributed;

/// What validation reports to the trainer (percent, the "ALL" rows of eval::EvalSummary).
struct ValidationResult {
  double adds_auc = 0;    // ADD-S AUC: decides the `best` checkpoint
  double addsym_auc = 0;  // ADD(S) AUC
  double add_auc = 0;
  double adds_2cm = 0;
  int64_t instances = 0;
  int64_t missed = 0;      // instances without a prediction of their class
  double median_t_cm = 0;  // diagnostics of the found instances (eval::PoseErrorStats); NaN if none
  double median_r_deg = 0;
  // Does the model learn orientation? eval::OrientationStats of the ALL row, degrees; NaN if none.
  double pred_yaw_spread_deg = std::numeric_limits<double>::quiet_NaN();  // mean over classes of the circular
  double true_yaw_spread_deg = std::numeric_limits<double>::quiet_NaN();  // std of predicted / true yaw
  double median_yaw_err_deg = std::numeric_limits<double>::quiet_NaN();
  double median_r_shape_deg = std::numeric_limits<double>::quiet_NaN();  // modulo the bare shape's symmetry
  double kp_offset_cm = std::numeric_limits<double>::quiet_NaN();  // mean |predicted - true keypoint offset|
  double seg_accuracy_pct = std::numeric_limits<double>::quiet_NaN();  // sampled points labelled right
  double seg_miou_pct = std::numeric_limits<double>::quiet_NaN();      // mean IoU of the object classes
  /// With an object encoder: its median rotation error on the ground-truth crops of the asymmetric objects of
  /// the validation split (segmentation and sampling left out; train/crop_pretrain.h). Set by the trainer.
  double crop_r_deg = std::numeric_limits<double>::quiet_NaN();
  /// Per-class diagnostics, eval::class_diagnostics_json (written as "classes" into the record); null: none.
  nlohmann::json classes;
};
/// Validation of the network on cfg.eval.split. Called in train mode; it must leave the network's mode as it
/// found it (eval::predict_split does) and must not draw from the trainer's streams.
using ValidationFn = std::function<ValidationResult(nn::kgpose::KGposeNet& net, const model::Config& cfg)>;

enum class TrainStatus {
  completed,    // all epochs done
  stopped,      // train.max_steps or train.max_minutes reached (a checkpoint was saved)
  interrupted,  // SIGINT / request_stop(): a checkpoint was saved at the end of the current step
  non_finite,   // a loss term was NaN or infinite: stopped without saving, the last good checkpoint is kept
};
const char* train_status_name(TrainStatus s);
/// kgpose_train's exit code: 0 for completed / stopped, 130 for interrupted (128 + SIGINT, the shell
/// convention), 3 for non_finite. (2 is a config/usage error, 1 any other error; see train_main.cpp.)
int train_exit_code(TrainStatus s);
/// The same, with interrupted mapped to 128 + `signal` (the signal that stopped the run: 143 for SIGTERM, 129
/// for SIGHUP); signal <= 0 (a stop requested by request_stop()) gives 130.
int train_exit_code(TrainStatus s, int signal);

struct TrainResult {
  TrainStatus status = TrainStatus::completed;
  int64_t step = 0;                           // optimiser steps done (global, across resumes)
  int64_t epoch = 0;                          // epoch the run would continue in
  std::string message;                        // one line for the user
  std::filesystem::path last_checkpoint;      // newest checkpoint written or resumed from (may be empty)
  std::map<std::string, double> last_losses;  // loss terms of the last finished step
  std::optional<ValidationResult> last_validation;
  double best_adds_auc = -1;  // < 0: no validation yet
  int stop_signal =
      0;  // interrupted: the signal that requested the stop (SIGINT, SIGTERM, ...); 0: request_stop()
};

struct TrainerOptions {
  /// Checkpoint directory to resume from (train_main resolves `--resume auto`); empty: a fresh run.
  std::filesystem::path resume;
  ValidationFn validate;             // empty: no validation, no `best` checkpoint
  std::ostream* progress = nullptr;  // progress bar destination; nullptr: none
  int progress_tty = -1;             // ProgressBar's tty argument
  /// Installs a handler of SIGINT, SIGTERM and SIGHUP for the duration of run(): the first of them requests a
  /// stop with a checkpoint at the end of the current step (a batch scheduler sends SIGTERM before it kills a
  /// job; closing the terminal sends SIGHUP), a second one kills. A SIGTERM or SIGHUP the process started
  /// with ignored (nohup) stays ignored.
  bool handle_sigint = true;
  /// The process group of a data-parallel run (see the file comment); must outlive run(). When set, rank and
  /// world_size are taken from it. nullptr: one process.
  const Distributed* dist = nullptr;
  /// Data shard of this process, set from `dist`; only rank 0 writes logs and checkpoints. world_size > 1
  /// needs `dist` (the ranks must agree on stops and reduce gradients).
  int rank = 0, world_size = 1;
  /// Called once the network is built (and restored when resuming), before the first step (with `dist`:
  /// after rank 0's weights were broadcast).
  std::function<void(nn::kgpose::KGposeNet& net)> after_build;
  /// Called after backward and before the optimiser step (with `dist`: after the gradient all-reduce).
  std::function<void(const std::vector<NamedParameter>& params)> after_backward;
  /// Test hooks: step = the 1-based global index of the step about to run / just finished.
  std::function<void(int64_t step, nn::kgpose::KGposeNet& net)> before_step;
  std::function<void(int64_t step, const std::map<std::string, double>& losses)> after_step;
};

/// Requests a stop at the end of the current step (what the SIGINT handler does); safe from a signal handler.
void request_stop();
bool stop_requested();
void clear_stop_request();
/// The signal whose handler requested the current stop (SIGINT, SIGTERM, SIGHUP, SIGUSR1), 0 when the stop
/// came from request_stop() or none was requested.
int stop_signal();

class Trainer {
 public:
  /// Validates cfg (and that train.batch_size is divisible by the world size). Nothing is read or written
  /// before run().
  Trainer(model::Config cfg, std::filesystem::path run_dir, TrainerOptions opt = {});
  ~Trainer();
  Trainer(const Trainer&) = delete;
  Trainer& operator=(const Trainer&) = delete;

  /// Trains until the epochs are done, a limit is reached, a stop is requested or a loss goes non-finite
  /// (see TrainStatus). Throws kg::Error on bad data, a config that does not fit the dataset, or a checkpoint
  /// that does not fit the config or the world size (naming the file / key). With `dist`, every rank must
  /// call it; an error on one rank only leaves the others blocked in a collective, so the caller must end
  /// the job then (kgpose_train calls Distributed::abort).
  TrainResult run();

  const model::Config& config() const { return cfg_; }
  const std::filesystem::path& run_dir() const { return run_dir_; }
  /// The network (after run() started); for tests and hooks.
  std::shared_ptr<nn::kgpose::KGposeNet> net() const { return net_; }

 private:
  struct State;
  model::Config cfg_;
  std::filesystem::path run_dir_;
  TrainerOptions opt_;
  std::shared_ptr<nn::kgpose::KGposeNet> net_;
};

}  // namespace kg::train

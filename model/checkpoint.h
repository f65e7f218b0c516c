// Training checkpoints: one directory per checkpoint,
//   <dir>/model.safetensors      model state_dict
//   <dir>/optimizer.safetensors  optimiser buffers (tensors) + step counts and group hyper-parameters
//   (metadata) <dir>/state.json             step, epoch, scheduler state, every RNG state
//   (Generator::to_string()),
//                                the merged config YAML, the kgpose version, the byte sizes of the two files
// Atomicity: the whole directory is written as <dir>.tmp-<pid>-<n> (each file fsynced, state.json last), then
// renamed to <dir> in one step, so <dir> either does not exist or is complete. A crash leaves only a .tmp-
// directory, which find_latest_checkpoint() ignores and CheckpointManager removes. load_checkpoint() still
// verifies state.json and the recorded file sizes, so a damaged or hand-copied partial checkpoint is reported
// ("... is incomplete: ...") instead of being half-loaded.
//
// A run directory keeps them under <run>/checkpoints/step-<9-digit step>/ plus checkpoints/best/ (hard links
// to the files of the best step checkpoint, copies where links fail); the last keep_last step checkpoints
// stay.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/serialize.h"

namespace kg::model {

/// The non-tensor part of a checkpoint (state.json).
struct TrainingState {
  int64_t step = 0;                                 // optimiser steps done
  int64_t epoch = 0;                                // epoch to continue in (0-based)
  nlohmann::json scheduler;                         // OneCycleLR::state(), or null
  std::map<std::string, std::string> rngs;          // name -> Generator::to_string()
  std::string config_yaml;                          // config_to_yaml() of the run
  std::string kgpose_version;                       // set by save_checkpoint()
  nlohmann::json extra = nlohmann::json::object();  // trainer-defined (best metric, data order, ...)
};

struct Checkpoint {
  TensorMap model;
  TensorMap optimizer;
  MetadataMap optimizer_meta;
  TrainingState state;
};

/// The kgpose version written into state.json.
std::string kgpose_version();

/// Writes `ck` as the directory `dir` atomically (see above); an existing `dir` is replaced (renamed aside,
/// the new one renamed in, the old one deleted). Throws kg::Error naming the path on I/O failure, leaving
/// `dir` as it was.
void save_checkpoint(const std::filesystem::path& dir, const Checkpoint& ck);

/// Reads a checkpoint directory. Throws kg::Error naming the directory when it is missing, incomplete
/// (no state.json, a missing file or one whose size differs from state.json's record), or corrupt
/// (bad JSON, bad safetensors, an RNG state that does not parse, a field of state.json of the wrong type or
/// out of range: step in [0, 999999999] and equal to a step-<N> folder's N, epoch in [0, step], the trainer's
/// extra fields batch_in_epoch, steps_per_epoch, total_steps, best_step, world_size, data_seed,
/// best_adds_auc). A run directory given instead of a checkpoint is named as such, with its latest
/// checkpoint.
Checkpoint load_checkpoint(const std::filesystem::path& dir);

/// The checks of load_checkpoint() without reading the tensors (cheap). Throws as load_checkpoint().
void verify_checkpoint(const std::filesystem::path& dir);

/// The complete step checkpoint with the highest step under <run_dir>/checkpoints (for `--resume auto`), or
/// nullopt when there is none. Temporary and damaged directories are skipped (reasons in *skipped if given).
std::optional<std::filesystem::path> find_latest_checkpoint(const std::filesystem::path& run_dir,
                                                            std::string* skipped = nullptr);

/// A step checkpoint that find_latest_checkpoint passed over, and why (verify_checkpoint's message).
struct SkippedCheckpoint {
  std::filesystem::path dir;
  std::string reason;
};
/// find_latest_checkpoint, listing in *skipped (newest first) every damaged step checkpoint newer than the
/// one returned (all of them when none is returned).
std::optional<std::filesystem::path> find_latest_checkpoint(const std::filesystem::path& run_dir,
                                                            std::vector<SkippedCheckpoint>* skipped);

/// Renames a damaged checkpoint directory to <dir>.damaged (<dir>.damaged-2, ... when taken), out of the way
/// of the step checkpoint a resumed run writes under the same name and of keep_last pruning (which never
/// touches it). Returns the new path. Throws kg::Error naming both paths when the rename fails.
std::filesystem::path set_aside_damaged_checkpoint(const std::filesystem::path& dir);

/// Throws kg::Error naming `file` and the tensor when a floating-point tensor of `tensors` holds a NaN or an
/// infinity (a damaged or diverged checkpoint), with the count and the first bad index.
void check_finite_tensors(const TensorMap& tensors, const std::string& file);

/// Names, writes and prunes the checkpoints of one run directory.
class CheckpointManager {
 public:
  /// Creates <run_dir>/checkpoints and removes leftovers of interrupted writes there; when the newest
  /// complete step checkpoint's extra.best_step names a step that best/ does not hold (a process killed
  /// inside mark_best()) and that step's checkpoint is still there, best/ is made from it again. keep_last
  /// >= 1.
  CheckpointManager(std::filesystem::path run_dir, int64_t keep_last);

  /// <run>/checkpoints/step-<9-digit step>; throws kg::Error for a step outside [0, 999999999].
  std::filesystem::path dir_for_step(int64_t step) const;
  std::filesystem::path best_dir() const { return ckpt_dir_ / "best"; }

  /// Saves as step-<ck.state.step>, then deletes the oldest step checkpoints beyond keep_last. Returns the
  /// path.
  std::filesystem::path save(const Checkpoint& ck);
  /// Makes `best` a copy (hard links) of the step checkpoint `src`, atomically replacing the previous best.
  void mark_best(const std::filesystem::path& src);
  /// Step checkpoints present, oldest first.
  std::vector<std::filesystem::path> list() const;

 private:
  void prune();
  std::filesystem::path run_dir_, ckpt_dir_;
  int64_t keep_last_;
};

}  // namespace kg::model

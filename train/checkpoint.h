// Training checkpoints: one directory per checkpoint,
//   <dir>/model.safetensors      model state_dict
//   <dir>/optimizer.safetensors  optimiser buffers (tensors) + step counts and group hyper-parameters (metadata)
//   <dir>/state.json             step, epoch, scheduler state, every RNG state (Generator::to_string()),
//                                the merged config YAML, the kgpose version, the byte sizes of the two files
// Atomicity: the whole directory is written as <dir>.tmp-<pid>-<n> (each file fsynced, state.json last), then
// renamed to <dir> in one step, so <dir> either does not exist or is complete. A crash leaves only a .tmp-
// directory, which find_latest_checkpoint() ignores and CheckpointManager removes. load_checkpoint() still
// verifies state.json and the recorded file sizes, so a damaged or hand-copied partial checkpoint is reported
// ("... is incomplete: ...") instead of being half-loaded.
//
// A run directory keeps them under <run>/checkpoints/step-<9-digit step>/ plus checkpoints/best/ (hard links to
// the files of the best step checkpoint, copies where links fail); the last keep_last step checkpoints stay.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "core/serialize.h"

namespace kg::train {

/// The non-tensor part of a checkpoint (state.json).
struct TrainingState {
  int64_t step = 0;   // optimiser steps done
  int64_t epoch = 0;  // epoch to continue in (0-based)
  nlohmann::json scheduler;                  // OneCycleLR::state(), or null
  std::map<std::string, std::string> rngs;   // name -> Generator::to_string()
  std::string config_yaml;                   // config_to_yaml() of the run
  std::string kgpose_version;                // set by save_checkpoint()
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
/// (bad JSON, bad safetensors, an RNG state that does not parse).
Checkpoint load_checkpoint(const std::filesystem::path& dir);

/// The checks of load_checkpoint() without reading the tensors (cheap). Throws as load_checkpoint().
void verify_checkpoint(const std::filesystem::path& dir);

/// The complete step checkpoint with the highest step under <run_dir>/checkpoints (for `--resume auto`), or
/// nullopt when there is none. Temporary and damaged directories are skipped (reasons in *skipped if given).
std::optional<std::filesystem::path> find_latest_checkpoint(const std::filesystem::path& run_dir,
                                                            std::string* skipped = nullptr);

/// Names, writes and prunes the checkpoints of one run directory.
class CheckpointManager {
 public:
  /// Creates <run_dir>/checkpoints and removes leftovers of interrupted writes there. keep_last >= 1.
  CheckpointManager(std::filesystem::path run_dir, int64_t keep_last);

  std::filesystem::path dir_for_step(int64_t step) const;
  std::filesystem::path best_dir() const { return ckpt_dir_ / "best"; }

  /// Saves as step-<ck.state.step>, then deletes the oldest step checkpoints beyond keep_last. Returns the path.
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

}  // namespace kg::train

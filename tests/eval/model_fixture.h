// Test helper for the model half of evaluation: one tiny synthetic dataset (kg_synth) and one untrained tiny
// KGposeNet saved as a checkpoint, made once per test program; running the kgpose_* programs.
#pragma once

#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <sys/wait.h>

#include "core/random.h"
#include "data/synth/dataset_writer.h"
#include "data/ycb_video.h"
#include "model/checkpoint.h"
#include "model/config.h"
#include "model/net_factory.h"
#include "test_util.h"
#include "tiny_synth_dataset.h"

namespace kg::eval::model_test {

/// tests/tiny_synth_dataset.h's dataset (seed 11); the last sequence (0002) is the val / keyframe split.
inline const std::filesystem::path& synth_root() {
  static kg::test::TempDir dir("eval_model_ds");
  static const std::filesystem::path root = [] {
    kg::test::make_tiny_synth_dataset(dir.path / "root", 11);
    return dir.path / "root";
  }();
  return root;
}

/// configs/tiny.yaml on synth_root().
inline model::Config tiny_config(const std::vector<std::string>& extra = {}) {
  std::vector<std::string> sets = {"data.root=" + synth_root().string()};
  sets.insert(sets.end(), extra.begin(), extra.end());
  return model::load_config(std::filesystem::path(KG_SOURCE_DIR) / "configs/tiny.yaml", sets);
}

/// An untrained network of tiny_config() with the dataset's model keypoints, saved once as a checkpoint.
struct TinyModel {
  model::Config cfg;
  std::shared_ptr<nn::kgpose::KGposeNet> net;
  std::filesystem::path checkpoint;
};

inline const TinyModel& tiny_model() {
  static kg::test::TempDir dir("eval_model_ck");
  static const TinyModel m = [] {
    TinyModel t;
    t.cfg = tiny_config();
    Generator gen(5);
    t.net = model::make_net(t.cfg, gen);
    const data::YcbVideoDataset ds(model::dataset_options(t.cfg, "val", false));
    t.net->set_model_keypoints(
        model::model_keypoints_tensor(ds, t.cfg.model.n_classes, t.cfg.model.n_keypoints));
    t.net->eval();
    model::Checkpoint ck;
    ck.model = t.net->state_dict();
    ck.state.step = 7;
    ck.state.config_yaml = model::config_to_yaml(t.cfg);
    t.checkpoint = dir.path / "ck";
    model::save_checkpoint(t.checkpoint, ck);
    return t;
  }();
  return m;
}

struct ProgramResult {
  int rc = -1;
  std::string output;  // stdout + stderr
};

/// Runs a shell command line, capturing its stdout (append 2>&1 for stderr too) and exit code.
inline ProgramResult run_command(const std::string& cmd) {
  ProgramResult r;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (p == nullptr) return r;
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof(buf), p)) > 0) r.output.append(buf, n);
  const int status = ::pclose(p);
  r.rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

/// Runs KG_BIN_DIR/<program> <args>, capturing stdout and stderr.
inline ProgramResult run_program(const std::string& program, const std::string& args) {
  return run_command(std::string(KG_BIN_DIR) + "/" + program + " " + args + " 2>&1");
}

inline std::string quoted(const std::filesystem::path& p) { return "'" + p.string() + "'"; }

}  // namespace kg::eval::model_test

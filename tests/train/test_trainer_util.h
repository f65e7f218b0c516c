// Helpers of the trainer tests: one tiny synthetic dataset per test program (made with kg_synth's library
// API), the tiny config pointed at it, metrics.jsonl readers and bitwise tensor-map comparison.
#pragma once

#include <gtest/gtest.h>

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <sys/wait.h>

#include <nlohmann/json.hpp>

#include "core/serialize.h"
#include "data/synth/dataset_writer.h"
#include "model/config.h"
#include "test_util.h"
#include "tiny_synth_dataset.h"

namespace kg::train::test {

/// A dataset of one-frame scenes at the demo's size (160x120) of the given classes, the last `held_out`
/// sequences held out (the keyframe split): the orientation tests' data.
inline void write_one_frame_scenes(const std::filesystem::path& root, const std::vector<int>& classes,
                                   int sequences, int held_out, int objects_per_frame, uint64_t seed) {
  data::synth::SynthOptions o;
  o.out = root;
  o.sequences = sequences;
  o.frames = 1;
  o.seed = seed;
  o.width = 160;
  o.height = 120;
  o.classes = classes;
  o.objects_per_frame = objects_per_frame;
  o.test_sequences = held_out;
  o.threads = 2;
  data::synth::generate_dataset(o);
}

/// tests/tiny_synth_dataset.h's dataset (seed 3): train has 4 frames (2 steps per epoch at batch 2).
inline const std::filesystem::path& tiny_dataset() {
  static kg::test::TempDir dir("trainer_ds");
  static const bool made = [] {
    kg::test::make_tiny_synth_dataset(dir.path / "root", 3);
    return true;
  }();
  (void)made;
  static const std::filesystem::path root = dir.path / "root";
  return root;
}

/// configs/tiny.yaml on the tiny dataset with extra overrides.
inline model::Config tiny_config(const std::vector<std::string>& extra = {},
                                 const std::string& file = "configs/tiny.yaml") {
  std::vector<std::string> sets = {"data.root=" + tiny_dataset().string()};
  sets.insert(sets.end(), extra.begin(), extra.end());
  return model::load_config(std::filesystem::path(KG_SOURCE_DIR) / file, sets);
}

/// metrics.jsonl records of a type ("train", "val", "error").
inline std::vector<nlohmann::json> read_metrics(const std::filesystem::path& run,
                                                const std::string& type = "train") {
  std::ifstream in(run / "metrics.jsonl");
  std::vector<nlohmann::json> out;
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    nlohmann::json j = nlohmann::json::parse(line);
    if (j.value("type", "") == type) out.push_back(j);
  }
  return out;
}

/// Same keys, shapes, dtypes and bit-identical values.
inline ::testing::AssertionResult same_tensors(const TensorMap& a, const TensorMap& b) {
  if (a.size() != b.size())
    return ::testing::AssertionFailure() << a.size() << " vs " << b.size() << " tensors";
  for (const auto& [k, t] : a) {
    auto it = b.find(k);
    if (it == b.end()) return ::testing::AssertionFailure() << "missing " << k;
    const Tensor& u = it->second;
    if (t.shape() != u.shape() || t.dtype() != u.dtype())
      return ::testing::AssertionFailure() << k << ": shape or dtype differs";
    const Tensor tc = t.contiguous(), uc = u.contiguous();
    const size_t bytes = static_cast<size_t>(tc.numel()) * size_of(tc.dtype());
    if (bytes && std::memcmp(tc.raw_data(), uc.raw_data(), bytes) != 0)
      return ::testing::AssertionFailure() << k << ": values differ";
  }
  return ::testing::AssertionSuccess();
}

struct RunResult {
  int code = 0;
  std::string output;
};

/// Runs KG_BIN_DIR/<program> with arguments (through the shell), capturing stdout + stderr.
inline RunResult run_program(const std::string& program, const std::string& args) {
  kg::test::TempDir tmp("trainer_run");
  const auto log = tmp.path / "out.log";
  const std::string cmd =
      std::string(KG_BIN_DIR) + "/" + program + " " + args + " > " + log.string() + " 2>&1";
  const int status = std::system(cmd.c_str());
  RunResult r;
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  std::ifstream in(log);
  std::ostringstream ss;
  ss << in.rdbuf();
  r.output = ss.str();
  return r;
}

}  // namespace kg::train::test

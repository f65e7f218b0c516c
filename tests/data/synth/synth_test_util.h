// Helpers for the kg_synth tests: fresh temp folders, one small generated dataset shared by the tests of the
// program, running the CLI programs and reading files.
#pragma once

#include <atomic>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <sys/wait.h>
#include <unistd.h>

#include "data/synth/dataset_writer.h"

namespace kg::synth_test {

inline std::filesystem::path fresh_dir(const std::string& tag) {
  static std::atomic<int> n{0};
  auto p = std::filesystem::temp_directory_path() /
           ("kg_synth_test_" + tag + "_" + std::to_string(::getpid()) + "_" + std::to_string(n++));
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p);
  return p;
}

inline std::string read_file(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

/// The small dataset most tests read: 3 sequences × 2 frames at 160×120, six classes (two symmetric), 4
/// objects.
inline data::synth::SynthOptions small_options(const std::filesystem::path& out) {
  data::synth::SynthOptions o;
  o.out = out;
  o.sequences = 3;
  o.frames = 2;
  o.seed = 7;
  o.width = 160;
  o.height = 120;
  o.classes = {2, 5, 10, 13, 14, 19};
  o.objects_per_frame = 4;
  o.test_sequences = 1;
  o.threads = 2;
  return o;
}

/// Generated once per test program run.
inline const std::filesystem::path& small_dataset() {
  static const std::filesystem::path root = [] {
    auto dir = fresh_dir("small");
    data::synth::generate_dataset(small_options(dir));
    return dir;
  }();
  return root;
}

struct RunResult {
  int code = 0;
  std::string output;  // stdout + stderr
};

/// Runs a program of KG_BIN_DIR with arguments, capturing its output.
inline RunResult run_program(const std::string& program, const std::string& args) {
  static std::atomic<int> n{0};
  const auto log = std::filesystem::temp_directory_path() /
                   ("kg_synth_run_" + std::to_string(::getpid()) + "_" + std::to_string(n++) + ".log");
  const std::string cmd =
      std::string(KG_BIN_DIR) + "/" + program + " " + args + " > " + log.string() + " 2>&1";
  const int status = std::system(cmd.c_str());
  RunResult r;
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.output = read_file(log);
  std::filesystem::remove(log);
  return r;
}

}  // namespace kg::synth_test

// KGposeNet vs its PyTorch statement (scripts/reference/kgpose_torch.py) at the tiny preset: one training
// step's outputs, loss terms, parameter gradients and BatchNorm running statistics agree within the script's
// stated tolerances; and the check does fail when one gradient is off by 5%. Needs /usr/bin/python3 with
// torch (Debian python3-torch, scripts/install_deps.sh --with-torch): without it the tests fail with a
// message saying so, unless KG_SKIP_TORCH=1 is set.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "core/ops.h"
#include "core/serialize.h"

namespace fs = std::filesystem;

namespace {

struct CmdResult {
  int status = -1;
  std::string log;
};

CmdResult run(const std::string& cmd, const fs::path& log) {
  CmdResult r;
  const int s = std::system((cmd + " > '" + log.string() + "' 2>&1").c_str());
  r.status = WIFEXITED(s) ? WEXITSTATUS(s) : 128;
  std::ifstream f(log);
  std::stringstream ss;
  ss << f.rdbuf();
  r.log = ss.str();
  return r;
}

fs::path fresh_dir(const std::string& tag) {
  const auto stamp = std::chrono::steady_clock::now().time_since_epoch().count();
  fs::path d = fs::temp_directory_path() / ("kg_torch_parity_" + tag + "_" + std::to_string(stamp));
  fs::create_directories(d);
  return d;
}

const char* kPython = "/usr/bin/python3";

// True when torch imports; otherwise records a failure (or skips with KG_SKIP_TORCH=1) and returns false.
bool torch_available(const fs::path& dir) {
  const CmdResult r = run(std::string(kPython) + " -c 'import torch'", dir / "import.log");
  if (r.status == 0) return true;
  const char* skip = std::getenv("KG_SKIP_TORCH");
  if (skip && std::string(skip) == "1") return false;
  ADD_FAILURE() << kPython << " cannot import torch (install Debian python3-torch: scripts/install_deps.sh "
                << "--with-torch), or set KG_SKIP_TORCH=1 to skip the PyTorch parity tests. Output:\n"
                << r.log;
  return false;
}

// Dumps the tiny preset's weights, inputs and one C++ step into dir; asserts success.
void dump_tiny(const fs::path& dir) {
  const fs::path prog = fs::path(KG_BIN_DIR) / "kgpose_reference_dump";
  ASSERT_TRUE(fs::exists(prog)) << prog << " is not built (ninja kgpose_reference_dump)";
  const CmdResult r =
      run(prog.string() + " --preset tiny --batch 2 --seed 3 --with-grads --out '" + dir.string() + "'",
          dir / "dump.log");
  ASSERT_EQ(r.status, 0) << r.log;
  for (const char* f : {"weights", "inputs", "outputs", "grads", "state_after"})
    ASSERT_TRUE(fs::exists(dir / (std::string(f) + ".safetensors"))) << f;
}

CmdResult parity(const fs::path& dir) {
  return run(std::string(kPython) + " '" + KG_SOURCE_DIR + "/scripts/reference/kgpose_torch.py' parity '" +
                 dir.string() + "'",
             dir / "parity.log");
}

}  // namespace

TEST(TorchParity, TinyPresetStepMatchesPyTorch) {
  const fs::path dir = fresh_dir("ok");
  if (!torch_available(dir)) {
    fs::remove_all(dir);
    if (!HasFailure()) GTEST_SKIP() << "KG_SKIP_TORCH=1 and torch is missing";
    return;
  }
  dump_tiny(dir);
  if (HasFatalFailure()) return;
  const CmdResult r = parity(dir);
  EXPECT_EQ(r.status, 0) << r.log;
  EXPECT_NE(r.log.find("PARITY OK"), std::string::npos) << r.log;
  fs::remove_all(dir);
}

TEST(TorchParity, CorruptedGradientIsReported) {
  const fs::path dir = fresh_dir("bad");
  if (!torch_available(dir)) {
    fs::remove_all(dir);
    if (!HasFailure()) GTEST_SKIP() << "KG_SKIP_TORCH=1 and torch is missing";
    return;
  }
  dump_tiny(dir);
  if (HasFatalFailure()) return;
  // Scale one mid-network gradient by 1.05: far beyond the stated gradient tolerance.
  kg::TensorMap grads = kg::load_safetensors(dir / "grads.safetensors");
  const std::string key = "up_fusion.1.rgbd_conv.weight";
  ASSERT_TRUE(grads.count(key)) << key;
  grads[key] = kg::mul(grads[key], 1.05);
  kg::save_safetensors(dir / "grads.safetensors", grads);
  const CmdResult r = parity(dir);
  EXPECT_EQ(r.status, 1) << r.log;
  EXPECT_NE(r.log.find("PARITY FAILED"), std::string::npos) << r.log;
  EXPECT_NE(r.log.find(key), std::string::npos) << "the failing tensor should be named:\n" << r.log;
  fs::remove_all(dir);
}

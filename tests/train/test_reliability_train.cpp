// Reliability of training (issue 28): file-system errors, unreadable data, damaged and hand-edited
// checkpoints, the run-directory lock, SIGTERM / SIGHUP, non-finite weights and thread-count bounds. Each
// test fails without its fix (a crash, a silent fallback or a silent success).
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <csignal>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/ops.h"
#include "core/random.h"
#include "core/serialize.h"
#include "model/checkpoint.h"
#include "model/net_factory.h"
#include "test_trainer_util.h"
#include "train/run_lock.h"
#include "train/trainer.h"

namespace kg::train {
namespace {

namespace fs = std::filesystem;
using kg::test::error_message;
using kg::test::TempDir;
using test::run_program;
using test::tiny_config;
using test::tiny_dataset;

std::string tiny_yaml() { return std::string(KG_SOURCE_DIR) + "/configs/tiny.yaml"; }

// A small checkpoint (one weight tensor, no optimiser state) in `dir`.
void write_small_checkpoint(const fs::path& dir, int64_t step) {
  Generator g(1);
  model::Checkpoint ck;
  ck.model = {{"fc.weight", randn({3, 2}, g)}};
  ck.state.step = step;
  ck.state.epoch = 1;
  ck.state.extra = {
      {"batch_in_epoch", 1}, {"steps_per_epoch", 2}, {"data_seed", 7u}, {"best_adds_auc", -1.0}};
  model::save_checkpoint(dir, ck);
}

// Rewrites state.json of `dir` with edit(j) applied (the recorded file sizes stay valid).
template <typename Edit>
void edit_state(const fs::path& dir, Edit edit) {
  nlohmann::json j = nlohmann::json::parse(read_text_file(dir / "state.json"));
  edit(j);
  std::ofstream(dir / "state.json") << j.dump(2);
}

// ---- Crashes 1: file-system errors are errors, not aborts ----

TEST(ReliabilityTrainMain, SymlinkLoopsAndOverlongPathsExit2NamingThePath) {
  TempDir dir("rel_loop");
  fs::create_symlink(dir.path / "loop2", dir.path / "loop1");
  fs::create_symlink(dir.path / "loop1", dir.path / "loop2");
  const std::string loop = (dir.path / "loop1").string();
  const std::string data = " --set data.root=" + tiny_dataset().string();
  const std::string cases[] = {
      "--config " + loop,
      "--config " + tiny_yaml() + data + " --run-dir " + loop + "/run",
      "--config " + tiny_yaml() + data + " --resume " + loop,
      "--config " + tiny_yaml() + " --set data.root=" + loop + " --run-dir " + (dir.path / "r").string(),
      "--config " + (dir.path / std::string(300, 'x')).string() + ".yaml",
  };
  for (const std::string& args : cases) {
    const auto r = run_program("kgpose_train", args);
    EXPECT_EQ(r.code, 2) << args << "\n" << r.output;
    EXPECT_NE(r.output.find("kgpose_train: error:"), std::string::npos) << args << "\n" << r.output;
    EXPECT_EQ(r.output.find("terminate called"), std::string::npos) << args << "\n" << r.output;
  }
  const auto r = run_program("kgpose_train", cases[0]);
  EXPECT_NE(r.output.find("loop1"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("symbolic links"), std::string::npos) << r.output;
}

// ---- Silent 1: a run that cannot read its data stops with an error ----

TEST(ReliabilityTrain, UnreadableTrainingFramesStopWithACountAndTheReason) {
  TempDir dir("rel_baddata");
  const fs::path root = dir.path / "root";
  fs::copy(tiny_dataset(), root, fs::copy_options::recursive);
  int broken = 0;
  for (const auto& e : fs::recursive_directory_iterator(root / "data"))
    if (e.path().filename().string().find("-color.png") != std::string::npos) {
      std::ofstream(e.path(), std::ios::trunc) << "not a png";
      ++broken;
    }
  ASSERT_GT(broken, 0);
  const model::Config cfg = tiny_config({"data.root=" + root.string(), "eval.every_epochs=0"});
  const std::string msg = error_message([&] { Trainer(cfg, dir.path / "run").run(); });
  EXPECT_NE(msg.find("4 of the 4 frames of the training split"), std::string::npos) << msg;
  EXPECT_NE(msg.find("failed to load"), std::string::npos) << msg;
  EXPECT_NE(msg.find("-color.png"), std::string::npos) << msg;  // the reason of the first failure
  // Nothing was checkpointed as if training had happened.
  EXPECT_FALSE(model::find_latest_checkpoint(dir.path / "run").has_value());
  EXPECT_FALSE(fs::exists(dir.path / "run" / "checkpoints" / "best"));
}

// ---- Silent 2: --resume auto names the damaged checkpoint it skips and keeps it ----

TEST(ReliabilityTrainMain, ResumeAutoReportsAndSetsAsideADamagedCheckpoint) {
  TempDir dir("rel_resume");
  const fs::path run = dir.path / "run";
  const std::string args = "--config " + tiny_yaml() + " --set data.root=" + tiny_dataset().string() +
                           " --run-dir " + run.string() + " --quiet --set eval.every_epochs=0 " +
                           "--set train.checkpoint_every=1";
  auto r = run_program("kgpose_train", args + " --set train.max_steps=2");
  ASSERT_EQ(r.code, 0) << r.output;
  const fs::path s2 = run / "checkpoints" / "step-000000002";
  ASSERT_TRUE(fs::exists(run / "checkpoints" / "step-000000001"));
  const uintmax_t full = fs::file_size(s2 / "model.safetensors");
  fs::resize_file(s2 / "model.safetensors", full - 7);  // truncated
  r = run_program("kgpose_train", args + " --set train.max_steps=3 --resume auto");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("skipped damaged checkpoint " + s2.string()), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("model.safetensors has"), std::string::npos) << r.output;  // why
  EXPECT_NE(r.output.find("resuming from " + (run / "checkpoints" / "step-000000001").string()),
            std::string::npos)
      << r.output;
  // The damaged folder was moved aside, not overwritten by the resumed run's step 2.
  const fs::path aside = run / "checkpoints" / "step-000000002.damaged";
  ASSERT_TRUE(fs::exists(aside / "model.safetensors")) << r.output;
  EXPECT_EQ(fs::file_size(aside / "model.safetensors"), full - 7);
  EXPECT_EQ(model::find_latest_checkpoint(run), run / "checkpoints" / "step-000000003");
}

TEST(ReliabilityCheckpoint, FindLatestListsTheSkippedCheckpointsWithReasons) {
  TempDir dir("rel_skip");
  model::CheckpointManager mgr(dir.path / "run", 5);
  write_small_checkpoint(mgr.dir_for_step(1), 1);
  write_small_checkpoint(mgr.dir_for_step(2), 2);
  write_small_checkpoint(mgr.dir_for_step(3), 3);
  std::ofstream(mgr.dir_for_step(3) / "state.json", std::ios::trunc) << "{ garbage";
  fs::remove(mgr.dir_for_step(2) / "optimizer.safetensors");
  std::vector<model::SkippedCheckpoint> skipped;
  EXPECT_EQ(model::find_latest_checkpoint(dir.path / "run", &skipped), mgr.dir_for_step(1));
  ASSERT_EQ(skipped.size(), 2u);
  EXPECT_EQ(skipped[0].dir, mgr.dir_for_step(3));
  EXPECT_NE(skipped[0].reason.find("not valid JSON"), std::string::npos) << skipped[0].reason;
  EXPECT_EQ(skipped[1].dir, mgr.dir_for_step(2));
  EXPECT_NE(skipped[1].reason.find("optimizer.safetensors is missing"), std::string::npos)
      << skipped[1].reason;
  // Set aside twice: the second gets its own name; neither is listed or pruned as a step checkpoint.
  EXPECT_EQ(model::set_aside_damaged_checkpoint(mgr.dir_for_step(3)),
            mgr.dir_for_step(3).string() + ".damaged");
  write_small_checkpoint(mgr.dir_for_step(3), 3);
  std::ofstream(mgr.dir_for_step(3) / "state.json", std::ios::trunc) << "{ garbage";
  EXPECT_EQ(model::set_aside_damaged_checkpoint(mgr.dir_for_step(3)),
            mgr.dir_for_step(3).string() + ".damaged-2");
  EXPECT_EQ(mgr.list().size(), 2u);
}

// ---- Silent 3: every field of state.json is type- and range-checked ----

TEST(ReliabilityCheckpoint, StateFieldsOfTheWrongTypeOrRangeAreNamed) {
  TempDir dir("rel_state");
  const fs::path ck = dir.path / "step-000000005";
  struct Case {
    const char* expect;
    std::function<void(nlohmann::json&)> edit;
  };
  const std::vector<Case> cases = {
      {"'step' = -5 is out of range", [](nlohmann::json& j) { j["step"] = -5; }},
      {"'step' = 1000000000000000 is out of range",
       [](nlohmann::json& j) { j["step"] = int64_t(1000000000000000); }},
      {"'step' must be an integer, got 1e+15", [](nlohmann::json& j) { j["step"] = 1e15; }},
      {"'epoch' must be an integer", [](nlohmann::json& j) { j["epoch"] = "1"; }},
      {"'epoch' = -1 is out of range", [](nlohmann::json& j) { j["epoch"] = -1; }},
      {"records step 6 but the folder is named for step 5", [](nlohmann::json& j) { j["step"] = 6; }},
      {"'extra.batch_in_epoch' = -2 is out of range",
       [](nlohmann::json& j) { j["extra"]["batch_in_epoch"] = -2; }},
      {"'extra.batch_in_epoch' = 3 exceeds", [](nlohmann::json& j) { j["extra"]["batch_in_epoch"] = 3; }},
      {"'extra.steps_per_epoch' must be an integer",
       [](nlohmann::json& j) { j["extra"]["steps_per_epoch"] = "2"; }},
      {"'extra.data_seed' must be a non-negative integer",
       [](nlohmann::json& j) { j["extra"]["data_seed"] = -1; }},
      {"'extra.best_adds_auc' must be a number",
       [](nlohmann::json& j) { j["extra"]["best_adds_auc"] = "high"; }},
      {"'extra.world_size' = 0 is out of range", [](nlohmann::json& j) { j["extra"]["world_size"] = 0; }},
      {"'extra' must be an object", [](nlohmann::json& j) { j["extra"] = 3; }},
      {"'scheduler' must be an object or null", [](nlohmann::json& j) { j["scheduler"] = 5; }},
      {"'config_yaml' must be a string", [](nlohmann::json& j) { j["config_yaml"] = 5; }},
  };
  for (const Case& c : cases) {
    write_small_checkpoint(ck, 5);
    EXPECT_NO_THROW(model::verify_checkpoint(ck));
    edit_state(ck, c.edit);
    const std::string msg = error_message([&] { model::load_checkpoint(ck); });
    EXPECT_NE(msg.find(c.expect), std::string::npos) << c.expect << "\n" << msg;
    EXPECT_NE(msg.find(ck.string()), std::string::npos) << msg;
  }
  model::CheckpointManager mgr(dir.path / "run", 2);
  EXPECT_NE(error_message([&] { mgr.dir_for_step(-1); }).find("out of range"), std::string::npos);
  EXPECT_NE(error_message([&] { mgr.dir_for_step(1000000000); }).find("out of range"), std::string::npos);
}

TEST(ReliabilityCheckpoint, RunDirectoryGivenAsACheckpointIsNamedWithItsLatest) {
  TempDir dir("rel_rundir");
  model::CheckpointManager mgr(dir.path / "run", 2);
  write_small_checkpoint(mgr.dir_for_step(4), 4);
  const std::string msg = error_message([&] { model::load_checkpoint(dir.path / "run"); });
  EXPECT_NE(msg.find("is a run directory, not a checkpoint"), std::string::npos) << msg;
  EXPECT_NE(msg.find(mgr.dir_for_step(4).string()), std::string::npos) << msg;
  EXPECT_EQ(msg.find("interrupted write"), std::string::npos) << msg;
}

// ---- Silent 4: one writer per run directory ----

TEST(ReliabilityRunLock, ASecondHolderIsRefusedNamingTheFirst) {
  TempDir dir("rel_lock");
  const fs::path run = dir.path / "run";
  {
    RunDirLock first(run);
    EXPECT_TRUE(fs::exists(run / kRunLockFile));
    EXPECT_NE(read_text_file(first.path()).find("pid " + std::to_string(::getpid())), std::string::npos);
    const std::string msg = error_message([&] { RunDirLock second(run); });
    EXPECT_NE(msg.find("is in use by another kgpose_train"), std::string::npos) << msg;
    EXPECT_NE(msg.find("pid " + std::to_string(::getpid())), std::string::npos) << msg;
    EXPECT_NE(msg.find(run.string()), std::string::npos) << msg;
  }
  // Released on destruction.
  EXPECT_NO_THROW(RunDirLock again(run));
}

TEST(ReliabilityRunLock, ALockFileLeftByADeadProcessIsTakenOver) {
  TempDir dir("rel_stale");
  const fs::path run = dir.path / "run";
  fs::create_directories(run);
  std::ofstream(run / kRunLockFile) << "pid 999999 on elsewhere since 2026-01-01 00:00:00 UTC\n";
  RunDirLock lock(run);
  const std::string now = read_text_file(lock.path());
  EXPECT_NE(now.find("pid " + std::to_string(::getpid())), std::string::npos) << now;
  EXPECT_EQ(now.find("999999"), std::string::npos) << now;
}

TEST(ReliabilityTrainMain, ARunDirectoryInUseIsRefused) {
  TempDir dir("rel_lock_cli");
  const fs::path run = dir.path / "run";
  RunDirLock held(run);  // as a running kgpose_train would
  const auto r =
      run_program("kgpose_train", "--config " + tiny_yaml() + " --set data.root=" + tiny_dataset().string() +
                                      " --run-dir " + run.string() + " --quiet --set train.max_steps=1");
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("is in use by another kgpose_train (pid " + std::to_string(::getpid())),
            std::string::npos)
      << r.output;
  EXPECT_FALSE(fs::exists(run / "checkpoints")) << r.output;
}

// ---- Silent 10: SIGTERM and SIGHUP save like Ctrl-C (unless ignored, as under nohup) ----

TEST(ReliabilityTrain, SigtermAndSighupSaveACheckpointAndGiveTheConventionalCode) {
  for (const auto& [sig, code] : {std::pair{SIGTERM, 143}, std::pair{SIGHUP, 129}}) {
    TempDir dir("rel_sigterm");
    TrainerOptions o;
    const int s = sig;
    o.after_step = [s](int64_t step, const std::map<std::string, double>&) {
      if (step == 1) std::raise(s);
    };
    const TrainResult r = Trainer(tiny_config({"train.checkpoint_every=0"}), dir.path / "run", o).run();
    EXPECT_EQ(r.status, TrainStatus::interrupted) << r.message;
    EXPECT_EQ(r.stop_signal, sig);
    EXPECT_EQ(train_exit_code(r.status, r.stop_signal), code);
    EXPECT_EQ(r.step, 1);
    EXPECT_TRUE(fs::exists(dir.path / "run" / "checkpoints" / "step-000000001" / "state.json"));
    struct sigaction now {};
    sigaction(sig, nullptr, &now);
    EXPECT_EQ(now.sa_handler, SIG_DFL);  // restored after run()
  }
  EXPECT_EQ(train_exit_code(TrainStatus::interrupted, 0), 130);  // request_stop()
  EXPECT_EQ(train_exit_code(TrainStatus::completed, SIGTERM), 0);
}

TEST(ReliabilityTrain, AnIgnoredSighupStaysIgnored) {
  // `nohup kgpose_train ...`: the terminal closing must not stop the run.
  TempDir dir("rel_nohup");
  struct sigaction ign {
  }, before{};
  ign.sa_handler = SIG_IGN;
  sigemptyset(&ign.sa_mask);
  sigaction(SIGHUP, &ign, &before);
  TrainerOptions o;
  o.after_step = [](int64_t step, const std::map<std::string, double>&) {
    if (step == 1) std::raise(SIGHUP);
  };
  const TrainResult r =
      Trainer(tiny_config({"train.max_steps=2", "eval.every_epochs=0"}), dir.path / "run", o).run();
  struct sigaction now {};
  sigaction(SIGHUP, &before, &now);
  EXPECT_EQ(r.status, TrainStatus::stopped) << r.message;
  EXPECT_EQ(r.step, 2);
  EXPECT_EQ(now.sa_handler, SIG_IGN);  // still ignored after run()
}

// ---- Silent 8: non-finite weights are refused on load, naming the tensor ----

TEST(ReliabilityTrain, NonFiniteWeightsAreRefusedNamingTheTensor) {
  TempDir dir("rel_nan");
  const TrainResult r =
      Trainer(tiny_config({"train.max_steps=1", "eval.every_epochs=0"}), dir.path / "run").run();
  ASSERT_EQ(r.status, TrainStatus::stopped) << r.message;
  const fs::path model = r.last_checkpoint / "model.safetensors";
  MetadataMap meta;
  TensorMap w = load_safetensors(model, &meta);
  std::string name;
  for (auto& [k, t] : w)
    if (t.dtype() == DType::f32 && t.numel() > 3 && name.empty()) {
      name = k;
      Tensor c = t.contiguous().clone();
      c.data<float>()[2] = std::nanf("");
      t = c;
    }
  ASSERT_FALSE(name.empty());
  const uintmax_t size = fs::file_size(model);
  save_safetensors(model, w, meta);
  ASSERT_EQ(fs::file_size(model), size);  // state.json's record still fits
  std::string msg = error_message([&] { model::load_model(r.last_checkpoint); });
  EXPECT_NE(msg.find("tensor '" + name + "'"), std::string::npos) << msg;
  EXPECT_NE(msg.find("non-finite"), std::string::npos) << msg;
  EXPECT_NE(msg.find(model.string()), std::string::npos) << msg;
  TrainerOptions o;
  o.resume = r.last_checkpoint;
  msg = error_message([&] { Trainer(tiny_config({"train.max_steps=2"}), dir.path / "run", o).run(); });
  EXPECT_NE(msg.find("tensor '" + name + "'"), std::string::npos) << msg;
}

// ---- Crashes 2: thread counts are bounded ----

TEST(ReliabilityConfig, ThreadCountsBeyondTheLimitNameTheKey) {
  std::string msg = error_message([] { tiny_config({"train.num_threads=100000"}); });
  EXPECT_NE(msg.find("train.num_threads"), std::string::npos) << msg;
  EXPECT_NE(msg.find("expected 0..1024"), std::string::npos) << msg;
  msg = error_message([] { tiny_config({"data.num_workers=100000"}); });
  EXPECT_NE(msg.find("data.num_workers"), std::string::npos) << msg;
  EXPECT_NO_THROW(tiny_config({"train.num_threads=1024"}));
}

// ---- Silent 5: the config reader accepts no directory, no hexadecimal and no out-of-range size ----

TEST(ReliabilityConfig, ADirectoryHexNumbersNegativeSeedsAndHugeSizesAreRefused) {
  TempDir dir("rel_cfg");
  std::string msg = error_message([&] { model::load_config(dir.path); });
  EXPECT_NE(msg.find("is a directory, expected a file"), std::string::npos) << msg;
  msg = error_message([] { tiny_config({"train.lr=0x10"}); });
  EXPECT_NE(msg.find("train.lr: expected a number, got '0x10'"), std::string::npos) << msg;
  const fs::path yaml = dir.path / "hex.yaml";
  std::ofstream(yaml) << "train:\n  lr: 0x10\n";
  msg = error_message([&] { model::load_config(yaml); });
  EXPECT_NE(msg.find("train.lr"), std::string::npos) << msg;
  EXPECT_NO_THROW(tiny_config({"train.lr=1e-3"}));
  EXPECT_NO_THROW(tiny_config({"train.lr=+0.5"}));
  msg = error_message([] { tiny_config({"train.seed=-1"}); });
  EXPECT_NE(msg.find("train.seed: expected >= 0"), std::string::npos) << msg;
  // Refused by the config check, before any buffer of 2e9 points is allocated (was std::bad_alloc).
  msg = error_message([] { tiny_config({"data.n_points=2000000000"}); });
  EXPECT_NE(msg.find("data.n_points"), std::string::npos) << msg;
  EXPECT_NE(msg.find("5120"), std::string::npos) << msg;  // 64 x 80 pixels of configs/tiny.yaml
  msg = error_message([] { tiny_config({"data.image_height=1000000"}); });
  EXPECT_NE(msg.find("data.image_height"), std::string::npos) << msg;
  // A huge value is quoted cut (silent 11).
  msg = error_message([] { tiny_config({"train.lr=" + std::string(1 << 20, 'x')}); });
  EXPECT_NE(msg.find("(1048576 characters)"), std::string::npos) << msg.substr(0, 200);
  EXPECT_LT(msg.size(), 400u);
}

}  // namespace
}  // namespace kg::train

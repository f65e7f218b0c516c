// Checkpoint directories: round trip, incomplete/corrupt detection, latest lookup, pruning, best.
#include <gtest/gtest.h>

#include <atomic>
#include <filesystem>
#include <fstream>

#include <unistd.h>

#include "core/atomic_file.h"
#include "core/ops.h"
#include "core/random.h"
#include "model/checkpoint.h"
#include "model/config.h"
#include "test_util.h"
#include "train/adamw.h"
#include "train/one_cycle.h"

namespace kg::train {
namespace {

namespace fs = std::filesystem;

using kg::test::TempDir;

using kg::test::error_message;

model::Checkpoint make_checkpoint(int64_t step) {
  Generator g(42);
  Tensor w = randn({4, 3}, g), b = randn({4}, g);
  w.set_requires_grad(true);
  b.set_requires_grad(true);
  AdamW opt({{"fc.weight", w}, {"fc.bias", b}}, AdamWOptions{});
  OneCycleOptions so;
  so.total_steps = 100;
  OneCycleLR sched(opt, so);
  for (int i = 0; i < 3; ++i) {
    w.set_grad(randn({4, 3}, g));
    b.set_grad(randn({4}, g));
    opt.step();
    sched.step();
  }
  model::Checkpoint ck;
  ck.model = {{"fc.weight", w.detach()}, {"fc.bias", b.detach()}};
  ck.optimizer = opt.state_tensors();
  ck.optimizer_meta = opt.state_metadata();
  ck.state.step = step;
  ck.state.epoch = 2;
  ck.state.scheduler = sched.state();
  ck.state.rngs = {{"train", g.to_string()}, {"loader", Generator(7).to_string()}};
  ck.state.config_yaml = model::config_to_yaml(model::Config{});
  ck.state.extra = {{"best_adds_auc", 0.5}};
  return ck;
}

TEST(Checkpoint, RoundTrip) {
  TempDir tmp;
  const model::Checkpoint ck = make_checkpoint(123);
  const fs::path dir = tmp.path / "ck";
  model::save_checkpoint(dir, ck);
  const model::Checkpoint back = model::load_checkpoint(dir);
  ASSERT_EQ(back.model.size(), 2u);
  for (const auto& [k, t] : ck.model) EXPECT_TRUE(test::all_close(back.model.at(k), t, 0, 0)) << k;
  ASSERT_EQ(back.optimizer.size(), ck.optimizer.size());
  for (const auto& [k, t] : ck.optimizer) EXPECT_TRUE(test::all_close(back.optimizer.at(k), t, 0, 0)) << k;
  EXPECT_EQ(back.optimizer_meta, ck.optimizer_meta);
  EXPECT_EQ(back.state.step, 123);
  EXPECT_EQ(back.state.epoch, 2);
  EXPECT_EQ(back.state.scheduler, ck.state.scheduler);
  EXPECT_EQ(back.state.rngs, ck.state.rngs);
  EXPECT_TRUE(Generator::from_string(back.state.rngs.at("train")) ==
              Generator::from_string(ck.state.rngs.at("train")));
  EXPECT_EQ(back.state.config_yaml, ck.state.config_yaml);
  EXPECT_TRUE(model::parse_config(back.state.config_yaml, "state.json") == model::Config{});
  EXPECT_EQ(back.state.kgpose_version, model::kgpose_version());
  EXPECT_EQ(back.state.extra["best_adds_auc"], 0.5);
  // No temporary directory is left behind.
  int entries = 0;
  for (const auto& e : fs::directory_iterator(tmp.path)) (void)e, ++entries;
  EXPECT_EQ(entries, 1);
  // Restoring the optimiser from it works.
  Tensor w = back.model.at("fc.weight").clone(), b = back.model.at("fc.bias").clone();
  w.set_requires_grad(true);
  b.set_requires_grad(true);
  AdamW opt({{"fc.weight", w}, {"fc.bias", b}}, AdamWOptions{});
  EXPECT_NO_THROW(opt.load_state(back.optimizer, back.optimizer_meta));
  EXPECT_EQ(opt.state("fc.weight")->step, 3);
}

TEST(Checkpoint, OverwriteReplacesWhole) {
  TempDir tmp;
  const fs::path dir = tmp.path / "ck";
  model::save_checkpoint(dir, make_checkpoint(1));
  model::save_checkpoint(dir, make_checkpoint(2));
  EXPECT_EQ(model::load_checkpoint(dir).state.step, 2);
}

TEST(Checkpoint, IncompleteOrCorruptIsDetected) {
  TempDir tmp;
  const fs::path dir = tmp.path / "ck";
  model::save_checkpoint(dir, make_checkpoint(5));
  // Missing commit marker (a write interrupted before state.json).
  fs::path moved = tmp.path / "state.json.bak";
  fs::rename(dir / "state.json", moved);
  std::string msg = error_message([&] { model::load_checkpoint(dir); });
  EXPECT_NE(msg.find("is incomplete"), std::string::npos) << msg;
  EXPECT_NE(msg.find("state.json"), std::string::npos) << msg;
  fs::rename(moved, dir / "state.json");
  EXPECT_NO_THROW(model::verify_checkpoint(dir));
  // A truncated model file.
  fs::resize_file(dir / "model.safetensors", fs::file_size(dir / "model.safetensors") - 5);
  msg = error_message([&] { model::load_checkpoint(dir); });
  EXPECT_NE(msg.find("model.safetensors has"), std::string::npos) << msg;
  // A missing optimiser file.
  model::save_checkpoint(dir, make_checkpoint(5));
  fs::remove(dir / "optimizer.safetensors");
  msg = error_message([&] { model::load_checkpoint(dir); });
  EXPECT_NE(msg.find("optimizer.safetensors is missing"), std::string::npos) << msg;
  // Garbage JSON and a bad RNG state.
  model::save_checkpoint(dir, make_checkpoint(5));
  { std::ofstream(dir / "state.json") << "{ not json"; }
  msg = error_message([&] { model::load_checkpoint(dir); });
  EXPECT_NE(msg.find("not valid JSON"), std::string::npos) << msg;
  model::save_checkpoint(dir, make_checkpoint(5));
  std::string st = read_text_file(dir / "state.json");
  const size_t p = st.find("\"loader\": \"");
  ASSERT_NE(p, std::string::npos);
  st.replace(p + 11, 4, "zzzz");
  { std::ofstream(dir / "state.json") << st; }
  msg = error_message([&] { model::load_checkpoint(dir); });
  EXPECT_NE(msg.find("RNG state 'loader'"), std::string::npos) << msg;
  msg = error_message([&] { model::load_checkpoint(tmp.path / "nope"); });
  EXPECT_NE(msg.find("does not exist"), std::string::npos) << msg;
}

TEST(Checkpoint, ManagerKeepsLastNFindsLatestAndBest) {
  TempDir tmp;
  const fs::path run = tmp.path / "run";
  EXPECT_FALSE(model::find_latest_checkpoint(run).has_value());
  model::CheckpointManager mgr(run, 2);
  fs::path p10 = mgr.save(make_checkpoint(10));
  mgr.mark_best(p10);
  mgr.save(make_checkpoint(20));
  fs::path p30 = mgr.save(make_checkpoint(30));
  auto all = mgr.list();
  ASSERT_EQ(all.size(), 2u);
  EXPECT_EQ(all[0].filename(), "step-000000020");
  EXPECT_EQ(all[1].filename(), "step-000000030");
  // best survives the pruning of its source
  EXPECT_FALSE(fs::exists(p10));
  EXPECT_EQ(model::load_checkpoint(mgr.best_dir()).state.step, 10);
  mgr.mark_best(p30);
  EXPECT_EQ(model::load_checkpoint(mgr.best_dir()).state.step, 30);
  EXPECT_EQ(model::load_checkpoint(p30).state.step, 30);  // hard links: the source is intact
  EXPECT_EQ(*model::find_latest_checkpoint(run), p30);
  // A damaged newest one and a leftover temp dir are skipped.
  fs::remove(p30 / "state.json");
  fs::create_directories(run / "checkpoints" / "step-000000040.tmp-1-0");
  std::string skipped;
  auto latest = model::find_latest_checkpoint(run, &skipped);
  ASSERT_TRUE(latest.has_value());
  EXPECT_EQ(latest->filename(), "step-000000020");
  EXPECT_NE(skipped.find("incomplete"), std::string::npos) << skipped;
  // A new manager cleans the temp leftovers.
  model::CheckpointManager again(run, 2);
  EXPECT_FALSE(fs::exists(run / "checkpoints" / "step-000000040.tmp-1-0"));
}

}  // namespace
}  // namespace kg::train

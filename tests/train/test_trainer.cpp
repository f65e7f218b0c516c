// The Trainer on a tiny synthetic dataset: checkpoint round trip, interrupted + resumed == uninterrupted (bit
// for bit), non-finite loss, Ctrl-C, the `best` checkpoint, and kgpose_train's command line.
#include <gtest/gtest.h>

#include <cmath>
#include <csignal>
#include <limits>
#include <sstream>

#include "core/ops.h"
#include "model/checkpoint.h"
#include "model/net_factory.h"
#include "test_trainer_util.h"
#include "train/distributed.h"
#include "train/grad_norms.h"
#include "train/trainer.h"

namespace kg::train {
namespace {

namespace fs = std::filesystem;
using kg::test::TempDir;
using test::read_metrics;
using test::same_tensors;
using test::tiny_config;

// The tiny config with the overrides of `base`, then those of `more`.
model::Config tiny_config_plus(const std::vector<std::string>& base, const std::vector<std::string>& more) {
  std::vector<std::string> all = base;
  all.insert(all.end(), more.begin(), more.end());
  return tiny_config(all);
}

// An uninterrupted run of `steps` steps in dir/full, and a run stopped after `stop` steps and resumed to
// `steps` in dir/split; configs from with({"train.max_steps=..."}). Returns the full run's and the resumed
// run's results.
template <typename With>
std::pair<TrainResult, TrainResult> full_and_resumed(const With& with, const fs::path& dir, int64_t stop,
                                                     int64_t steps) {
  const std::string total = "train.max_steps=" + std::to_string(steps);
  const TrainResult full = Trainer(with({total}), dir / "full").run();
  const TrainResult first = Trainer(with({"train.max_steps=" + std::to_string(stop)}), dir / "split").run();
  EXPECT_EQ(first.status, TrainStatus::stopped) << first.message;
  EXPECT_EQ(first.step, stop);
  TrainerOptions o;
  o.resume = first.last_checkpoint;
  return {full, Trainer(with({total}), dir / "split", o).run()};
}

// Train records of two runs: the same steps, lr and every loss term, bit for bit.
void expect_same_records(const std::vector<nlohmann::json>& a, const std::vector<nlohmann::json>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i]["step"], b[i]["step"]);
    EXPECT_EQ(a[i]["lr"].get<double>(), b[i]["lr"].get<double>()) << "step " << i + 1;
    for (const auto& [k, v] : a[i]["loss"].items())
      EXPECT_EQ(v.get<double>(), b[i]["loss"][k].get<double>()) << "step " << i + 1 << " term " << k;
  }
}

TEST(Trainer, CheckpointRoundTrip) {
  TempDir dir("trainer_ck");
  const model::Config cfg = tiny_config({"train.max_steps=2", "train.checkpoint_every=1"});
  Trainer tr(cfg, dir.path / "run");
  const TrainResult r = tr.run();
  EXPECT_EQ(r.status, TrainStatus::stopped) << r.message;
  EXPECT_EQ(r.step, 2);
  ASSERT_EQ(r.last_checkpoint, dir.path / "run" / "checkpoints" / "step-000000002");
  const model::Checkpoint ck = model::load_checkpoint(r.last_checkpoint);
  EXPECT_EQ(ck.state.step, 2);
  EXPECT_EQ(ck.state.extra.at("batch_in_epoch").get<int64_t>(), 2);
  EXPECT_EQ(ck.state.extra.at("steps_per_epoch").get<int64_t>(), 2);
  EXPECT_TRUE(same_tensors(ck.model, tr.net()->state_dict()));
  EXPECT_FALSE(ck.optimizer.empty());
  EXPECT_EQ(ck.state.scheduler.at("last_step").get<int64_t>(), 2);
  EXPECT_EQ(model::parse_config(ck.state.config_yaml), cfg);
  EXPECT_EQ(model::load_config(dir.path / "run" / "config.yaml"), cfg);
  // keep_last = 2 of the tiny config: step 1 and 2 are both kept.
  EXPECT_TRUE(fs::exists(dir.path / "run" / "checkpoints" / "step-000000001"));
  // The inference path restores the same weights.
  const model::LoadedModel m = model::load_model(r.last_checkpoint);
  EXPECT_TRUE(same_tensors(m.net->state_dict(), ck.model));
  EXPECT_EQ(m.step, 2);
  // Two logged steps with every term.
  const auto recs = read_metrics(dir.path / "run");
  ASSERT_EQ(recs.size(), 2u);
  for (const char* k : {"seg", "kp", "geom", "t", "rot", "total"})
    EXPECT_TRUE(recs[1]["loss"].contains(k)) << k;
  EXPECT_GT(recs[1]["lr"].get<double>(), 0.0);
  EXPECT_FALSE(fs::is_empty(dir.path / "run" / "tb"));
}

TEST(Trainer, InterruptedAndResumedEqualsUninterrupted) {
  TempDir dir("trainer_resume");
  // 3 epochs of 2 steps; the interruption at step 3 falls inside epoch 1.
  const std::vector<std::string> base = {"train.epochs=3", "train.checkpoint_every=0"};
  auto with = [&](const std::vector<std::string>& more) { return tiny_config_plus(base, more); };
  const auto [full, second] = full_and_resumed(with, dir.path, 3, 6);
  ASSERT_EQ(full.step, 6) << full.message;
  ASSERT_EQ(second.step, 6) << second.message;

  const auto a = read_metrics(dir.path / "full"), b = read_metrics(dir.path / "split");
  ASSERT_EQ(a.size(), 6u);
  ASSERT_EQ(b.size(), 6u);
  expect_same_records(a, b);
  const model::Checkpoint ca = model::load_checkpoint(full.last_checkpoint),
                          cb = model::load_checkpoint(second.last_checkpoint);
  EXPECT_TRUE(same_tensors(ca.model, cb.model));
  EXPECT_TRUE(same_tensors(ca.optimizer, cb.optimizer));
  EXPECT_EQ(ca.state.scheduler, cb.state.scheduler);
}

// The object encoder's crop stream (train.object_crops, its pretraining) keeps the resume exact: the crops of
// a step come from the step's own stream, and a resumed run does not pretrain again.
TEST(Trainer, InterruptedAndResumedWithObjectCropsAndPixelSegmentationEqualsUninterrupted) {
  TempDir dir("trainer_resume_crops");
  const std::vector<std::string> base = {"train.epochs=3",
                                         "train.checkpoint_every=0",
                                         "model.object_encoder=[8,8]",
                                         "model.object_translation=true",
                                         "train.object_crops=4",
                                         "train.object_crop_points=16",
                                         "train.object_crop_pretrain_steps=3",
                                         "model.pixel_seg_head=true",
                                         "train.pixel_seg_weight=2"};
  auto with = [&](const std::vector<std::string>& more) { return tiny_config_plus(base, more); };
  const auto [full, second] = full_and_resumed(with, dir.path, 3, 4);
  ASSERT_EQ(full.step, 4) << full.message;
  ASSERT_EQ(second.step, 4) << second.message;

  const auto a = read_metrics(dir.path / "full"), b = read_metrics(dir.path / "split");
  ASSERT_EQ(a.size(), 4u);
  ASSERT_EQ(b.size(), 4u);
  for (size_t i = 0; i < 4; ++i) {
    ASSERT_TRUE(a[i]["loss"].contains("crop_rot")) << a[i].dump();
    ASSERT_TRUE(a[i]["loss"].contains("crop_t")) << a[i].dump();
    ASSERT_TRUE(a[i]["loss"].contains("pixel_seg")) << a[i].dump();
    EXPECT_TRUE(std::isfinite(a[i]["loss"]["pixel_seg"].get<double>())) << a[i].dump();
  }
  expect_same_records(a, b);
  EXPECT_TRUE(same_tensors(model::load_checkpoint(full.last_checkpoint).model,
                           model::load_checkpoint(second.last_checkpoint).model));
  // One pretraining record (the 3 steps), written by the first run of each directory only.
  EXPECT_EQ(read_metrics(dir.path / "full", "crop_pretrain").size(), 1u);
  EXPECT_EQ(read_metrics(dir.path / "split", "crop_pretrain").size(), 1u);
}

// train.object_crop_threads: the crops train the encoder on a thread of their own, not inside the network's
// steps; each validation and checkpoint sees the stream's weights of that moment, and the run reports its
// steps.
TEST(Trainer, ConcurrentCropStreamTrainsTheEncoderBesideTheSteps) {
  TempDir dir("trainer_crop_stream");
  const model::Config cfg =
      tiny_config({"train.epochs=3", "train.checkpoint_every=0", "model.object_encoder=[8,8]",
                   "model.object_translation=true", "train.object_crops=4", "train.object_crop_points=16",
                   "train.object_crop_threads=1", "train.delta_first=0", "train.delta_second=0",
                   "train.deterministic=false"});
  auto encoder_of = [](const TensorMap& m) {
    TensorMap e;
    for (const auto& [k, v] : m)
      if (k.rfind("object_encoder.", 0) == 0) e.emplace(k, v.clone());
    return e;
  };
  const TensorMap initial = encoder_of(model::untrained_model(cfg).net->state_dict());
  ASSERT_FALSE(initial.empty());
  TrainerOptions o;
  std::vector<TensorMap> validated;
  o.validate = [&](nn::kgpose::KGposeNet& net, const model::Config&) {
    validated.push_back(encoder_of(net.state_dict()));
    return ValidationResult{};
  };
  const TrainResult r = Trainer(cfg, dir.path / "run", o).run();
  ASSERT_EQ(r.status, TrainStatus::completed) << r.message;
  EXPECT_NE(r.message.find("concurrent crop steps"), std::string::npos) << r.message;
  for (const auto& rec : read_metrics(dir.path / "run"))
    EXPECT_FALSE(rec["loss"].contains("crop_rot")) << "crops inside the network's steps: " << rec.dump();
  const auto val = read_metrics(dir.path / "run", "val");
  ASSERT_EQ(val.size(), 3u);
  EXPECT_GE(val.back()["crop_steps"].get<int64_t>(), val.front()["crop_steps"].get<int64_t>());
  ASSERT_EQ(validated.size(), 3u);
  // The encoder moved (only the stream trains it), and the last checkpoint holds what was validated last.
  EXPECT_FALSE(same_tensors(validated.back(), initial));
  EXPECT_TRUE(same_tensors(encoder_of(model::load_checkpoint(r.last_checkpoint).model), validated.back()));
}

TEST(Trainer, PixelSegmentationLossFallsAndOnlyItsWeightMovesTheTotal) {
  TempDir dir("trainer_pixel_seg");
  const std::vector<std::string> base = {"train.epochs=6", "train.checkpoint_every=0",
                                         "model.pixel_seg_head=true"};
  auto with = [&](const std::vector<std::string>& more) { return tiny_config_plus(base, more); };
  const TrainResult r = Trainer(with({"train.pixel_seg_weight=50"}), dir.path / "a").run();
  ASSERT_EQ(r.step, 12) << r.message;
  const auto a = read_metrics(dir.path / "a");
  ASSERT_EQ(a.size(), 12u);
  const double first = a.front()["loss"]["pixel_seg"].get<double>(),
               last = a.back()["loss"]["pixel_seg"].get<double>();
  EXPECT_LT(last, 0.85 * first) << first << " -> " << last;  // 3.13 -> 2.39 in 12 steps of the warm-up
  // total = the paper's terms + weight · pixel_seg at the first step (same network, same batch).
  const TrainResult r0 =
      Trainer(with({"train.pixel_seg_weight=0", "train.max_steps=1"}), dir.path / "b").run();
  ASSERT_EQ(r0.step, 1) << r0.message;
  const auto b = read_metrics(dir.path / "b");
  ASSERT_EQ(b.size(), 1u);
  const double total = a.front()["loss"]["total"].get<double>();
  EXPECT_NEAR(total,
              b.front()["loss"]["total"].get<double>() + 50 * a.front()["loss"]["pixel_seg"].get<double>(),
              1e-5 * std::max(1.0, std::abs(total)));
  EXPECT_DOUBLE_EQ(a.front()["loss"]["pixel_seg"].get<double>(),
                   b.front()["loss"]["pixel_seg"].get<double>());
}

TEST(Trainer, GradientNormDiagnosticRecordsEachTermAndChangesNothing) {
  TempDir dir("trainer_gradnorm");
  const std::vector<std::string> base = {"train.max_steps=3", "train.checkpoint_every=0"};
  auto with = [&](const std::vector<std::string>& more) { return tiny_config_plus(base, more); };
  const TrainResult plain = Trainer(with({}), dir.path / "plain").run();
  const TrainResult diag = Trainer(with({"train.grad_norm_every=2"}), dir.path / "diag").run();
  ASSERT_EQ(plain.step, 3) << plain.message;
  ASSERT_EQ(diag.step, 3) << diag.message;
  // The extra backward passes leave the training itself bit for bit as it was.
  const auto a = read_metrics(dir.path / "plain"), b = read_metrics(dir.path / "diag");
  ASSERT_EQ(a.size(), 3u);
  ASSERT_EQ(b.size(), 3u);
  for (size_t i = 0; i < 3; ++i)
    for (const auto& [k, v] : a[i]["loss"].items())
      EXPECT_EQ(v.get<double>(), b[i]["loss"][k].get<double>()) << "step " << i + 1 << " term " << k;
  EXPECT_TRUE(same_tensors(model::load_checkpoint(plain.last_checkpoint).model,
                           model::load_checkpoint(diag.last_checkpoint).model));
  EXPECT_TRUE(read_metrics(dir.path / "plain", "grad_norms").empty());

  const auto g = read_metrics(dir.path / "diag", "grad_norms");
  ASSERT_EQ(g.size(), 1u);
  EXPECT_EQ(g[0]["step"], 2);
  const nlohmann::json& n = g[0]["norms"];
  for (const char* term : {"seg", "kp", "geom"}) {
    ASSERT_TRUE(n.contains(term)) << term;
    for (const char* group : {"trunk", "rgb", "points", "fusion"})
      EXPECT_GT(n[term].value(group, 0.0), 0.0) << term << " / " << group;
    // trunk = rgb + points + fusion in quadrature.
    const double rgb = n[term]["rgb"], pts = n[term]["points"], fus = n[term]["fusion"];
    EXPECT_NEAR(n[term]["trunk"].get<double>(), std::sqrt(rgb * rgb + pts * pts + fus * fus),
                1e-9 * n[term]["trunk"].get<double>());
  }
  // Each head gets the gradient of its own terms only.
  EXPECT_GT(n["seg"].value("seg_head", 0.0), 0.0);
  EXPECT_EQ(n["seg"].value("kp_head", 0.0), 0.0);
  EXPECT_EQ(n["seg"].value("pose_branch", 0.0), 0.0);
  EXPECT_GT(n["kp"].value("kp_head", 0.0), 0.0);
  EXPECT_EQ(n["kp"].value("seg_head", 0.0), 0.0);
}

TEST(Trainer, ParameterGroupsOfTheDiagnostic) {
  EXPECT_EQ(parameter_group("cnn.layer1.0.conv1.weight"), "rgb");
  EXPECT_EQ(parameter_group("rndla.fc0.weight"), "points");
  EXPECT_EQ(parameter_group("seg_head.0.weight"), "seg_head");
  EXPECT_EQ(parameter_group("kp_head.2.bias"), "kp_head");
  for (const char* p :
       {"kp_graph.lin.weight", "local_graph.0.theta", "rot_head.0.weight", "trans_head.1.bias"})
    EXPECT_EQ(parameter_group(p), "pose_branch") << p;
  EXPECT_EQ(parameter_group("ds_fusion.0.rgb_att.conv.weight"), "fusion");
  EXPECT_EQ(parameter_group("final_bn.weight"), "fusion");
}

TEST(Trainer, NonFiniteLossStopsAndKeepsLastGoodCheckpoint) {
  TempDir dir("trainer_nan");
  TrainerOptions o;
  o.before_step = [](int64_t step, nn::kgpose::KGposeNet& net) {
    if (step != 2) return;
    const Tensor w = net.named_parameters().front().second;  // the first conv of the RGB branch
    copy_into(w, full(w.shape(), std::numeric_limits<double>::quiet_NaN(), w.dtype()));
  };
  const TrainResult r = Trainer(tiny_config({"train.checkpoint_every=1"}), dir.path / "run", o).run();
  EXPECT_EQ(r.status, TrainStatus::non_finite);
  EXPECT_EQ(train_exit_code(r.status), 3);
  EXPECT_EQ(r.step, 1);
  EXPECT_NE(r.message.find("step 2"), std::string::npos) << r.message;
  EXPECT_NE(r.message.find("term '"), std::string::npos) << r.message;
  EXPECT_NE(r.message.find("step-000000001"), std::string::npos) << r.message;
  EXPECT_EQ(model::find_latest_checkpoint(dir.path / "run"),
            dir.path / "run" / "checkpoints" / "step-000000001");
  // The kept checkpoint has finite weights.
  for (const auto& [k, t] : model::load_checkpoint(r.last_checkpoint).model) {
    if (!is_floating(t.dtype())) continue;
    for (double v : t.to_vector<double>()) ASSERT_TRUE(std::isfinite(v)) << k;
  }
  EXPECT_EQ(read_metrics(dir.path / "run", "error").size(), 1u);
}

TEST(Trainer, CtrlCSavesACheckpointAndReturnsInterrupted) {
  TempDir dir("trainer_sigint");
  TrainerOptions o;
  o.after_step = [](int64_t step, const std::map<std::string, double>&) {
    if (step == 1) std::raise(SIGINT);
  };
  const TrainResult r = Trainer(tiny_config({"train.checkpoint_every=0"}), dir.path / "run", o).run();
  EXPECT_EQ(r.status, TrainStatus::interrupted) << r.message;
  EXPECT_EQ(train_exit_code(r.status), 130);
  EXPECT_EQ(r.step, 1);
  ASSERT_TRUE(fs::exists(dir.path / "run" / "checkpoints" / "step-000000001" / "state.json"));
  const model::Checkpoint ck = model::load_checkpoint(r.last_checkpoint);
  EXPECT_EQ(ck.state.extra.at("batch_in_epoch").get<int64_t>(), 1);
  // The handler is removed again after run().
  struct sigaction now {};
  sigaction(SIGINT, nullptr, &now);
  EXPECT_EQ(now.sa_handler, SIG_DFL);
}

TEST(Trainer, BestCheckpointFollowsValidation) {
  TempDir dir("trainer_best");
  TrainerOptions o;
  int calls = 0;
  o.validate = [&](nn::kgpose::KGposeNet& net, const model::Config&) {
    EXPECT_TRUE(net.is_training());
    ValidationResult v;
    v.adds_auc = ++calls == 1 ? 40.0 : 20.0;  // epoch 0 is the best
    v.missed = 3;
    v.median_t_cm = 1.5;
    v.median_r_deg = std::numeric_limits<double>::quiet_NaN();  // no asymmetric instance found
    v.pred_yaw_spread_deg = 3.3;                                // a model stuck at one rotation per class
    v.true_yaw_spread_deg = 101.5;
    v.median_r_shape_deg = 12.0;
    v.classes = nlohmann::json::array({{{"id", 2}, {"orientation", {{"pred_yaw_spread_deg", 3.3}}}}});
    return v;
  };
  std::ostringstream log;
  o.progress = &log;
  o.progress_tty = 0;
  const TrainResult r = Trainer(tiny_config({"train.checkpoint_every=0"}), dir.path / "run", o).run();
  ASSERT_EQ(r.status, TrainStatus::completed) << r.message;
  EXPECT_EQ(calls, 2);
  // Each validation is reported on its own line of the progress output.
  EXPECT_NE(log.str().find(
                "validation at step 2 on 'val' (0 instances): ADD-S AUC 40.00, ADD(S) AUC 0.00, 3 missed; "
                "segmentation mIoU n/a %; median translation error 1.50 cm, rotation n/a deg; pred yaw "
                "spread 3.3 of true 101.5 deg"),
            std::string::npos)
      << log.str();
  EXPECT_EQ(r.best_adds_auc, 40.0);
  const model::Checkpoint best = model::load_checkpoint(dir.path / "run" / "checkpoints" / "best");
  EXPECT_EQ(best.state.step, 2);
  EXPECT_EQ(best.state.extra.at("best_step").get<int64_t>(), 2);
  const auto val = read_metrics(dir.path / "run", "val");
  ASSERT_EQ(val.size(), 2u);
  EXPECT_EQ(val[1]["adds_auc"].get<double>(), 20.0);
  EXPECT_EQ(val[1]["missed"].get<int64_t>(), 3);
  EXPECT_EQ(val[1]["median_t_cm"].get<double>(), 1.5);
  EXPECT_TRUE(val[1]["median_r_deg"].is_null());
  // The orientation diagnostics: the ALL summary and the per-class list; what was not given is null.
  EXPECT_EQ(val[1]["pred_yaw_spread_deg"].get<double>(), 3.3);
  EXPECT_EQ(val[1]["true_yaw_spread_deg"].get<double>(), 101.5);
  EXPECT_EQ(val[1]["median_r_shape_deg"].get<double>(), 12.0);
  EXPECT_TRUE(val[1]["median_yaw_err_deg"].is_null());
  EXPECT_TRUE(val[1]["kp_offset_cm"].is_null());
  ASSERT_EQ(val[1]["classes"].size(), 1u);
  EXPECT_EQ(val[1]["classes"][0]["orientation"]["pred_yaw_spread_deg"].get<double>(), 3.3);
}

/// The program's process group (one process here; MPI can be initialised once per process, so this shares
/// the group with test_distributed.cpp when both run in one process: the later one leaves MPI to the first).
Distributed& one_process_group() {
  static Distributed dist;
  return dist;
}

TEST(Trainer, GroupOfOneProcessIsBitIdenticalAndRecordsTheWorldSize) {
  TempDir dir("trainer_group1");
  const model::Config cfg = tiny_config({"train.max_steps=2", "train.checkpoint_every=0"});
  ASSERT_EQ(one_process_group().world_size(), 1);
  TrainerOptions o;
  o.dist = &one_process_group();
  const TrainResult a = Trainer(cfg, dir.path / "plain").run();
  const TrainResult b = Trainer(cfg, dir.path / "group", o).run();
  ASSERT_EQ(a.step, 2) << a.message;
  ASSERT_EQ(b.step, 2) << b.message;
  EXPECT_EQ(a.last_losses, b.last_losses);
  const model::Checkpoint ca = model::load_checkpoint(a.last_checkpoint),
                          cb = model::load_checkpoint(b.last_checkpoint);
  EXPECT_TRUE(same_tensors(ca.model, cb.model));
  EXPECT_TRUE(same_tensors(ca.optimizer, cb.optimizer));
  EXPECT_EQ(ca.state.extra.at("world_size").get<int64_t>(), 1);

  // The same checkpoint as if written by 2 processes cannot be resumed by one.
  model::Checkpoint c2 = cb;
  c2.state.extra["world_size"] = 2;
  const fs::path ck2 = dir.path / "two" / "checkpoints" / "step-000000002";
  fs::create_directories(ck2.parent_path());
  model::save_checkpoint(ck2, c2);
  TrainerOptions r;
  r.resume = ck2;
  const std::string msg = kg::test::error_message(
      [&] { Trainer(tiny_config({"train.max_steps=3"}), dir.path / "two", r).run(); });
  EXPECT_NE(msg.find("written by 2 process(es)"), std::string::npos) << msg;
  EXPECT_NE(msg.find("this run has 1"), std::string::npos) << msg;
  EXPECT_NE(msg.find("mpirun -np 2"), std::string::npos) << msg;
}

TEST(Trainer, SeveralRanksNeedAProcessGroup) {
  TrainerOptions o;
  o.rank = 0;
  o.world_size = 2;
  const std::string msg = kg::test::error_message([&] { Trainer(tiny_config(), "/nonexistent/run", o); });
  EXPECT_NE(msg.find("needs TrainerOptions::dist"), std::string::npos) << msg;
}

TEST(Trainer, TrainsOnABopRoot) {
  TempDir dir("trainer_bop");
  kg::test::make_tiny_synth_dataset(dir.path / "bop", 3, data::synth::SynthFormat::Bop);
  const model::Config cfg =
      tiny_config({"data.kind=bop", "data.root=" + (dir.path / "bop").string(), "data.train_split=train_pbr",
                   "data.val_split=test", "eval.split=test", "train.max_steps=2"});
  const TrainResult r = Trainer(cfg, dir.path / "run").run();
  ASSERT_EQ(r.status, TrainStatus::stopped) << r.message;
  EXPECT_EQ(r.step, 2);
  const auto train = read_metrics(dir.path / "run");
  ASSERT_EQ(train.size(), 2u);
  for (const auto& rec : train) EXPECT_TRUE(std::isfinite(rec["loss"]["total"].get<double>()));
  EXPECT_TRUE(fs::exists(dir.path / "run" / "checkpoints" / "step-000000002"));
  // The same frames in the YCB layout give the same segmentation and keypoint targets: the first step's
  // segmentation loss (before any update) is equal.
  const auto ycb = Trainer(tiny_config({"train.max_steps=1"}), dir.path / "run_ycb").run();
  ASSERT_EQ(ycb.status, TrainStatus::stopped) << ycb.message;
  EXPECT_EQ(read_metrics(dir.path / "run_ycb").at(0)["loss"]["seg"].get<double>(),
            train.at(0)["loss"]["seg"].get<double>());
}

TEST(TrainMain, ConfigErrorsNameTheKeyAndExit2) {
  const std::string cfgfile = std::string(KG_SOURCE_DIR) + "/configs/tiny.yaml";
  auto r = test::run_program("kgpose_train", "--config " + cfgfile + " --set train.lrr=1");
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("train.lrr"), std::string::npos) << r.output;
  r = test::run_program("kgpose_train", "--config /nonexistent/x.yaml");
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("/nonexistent/x.yaml"), std::string::npos) << r.output;
  r = test::run_program("kgpose_train", "--config " + cfgfile + " --set data.root=/nonexistent/root");
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("data.root"), std::string::npos) << r.output;
}

TEST(TrainMain, TrainsAndResumesFromTheCommandLine) {
  TempDir dir("trainer_cli");
  const std::string args = "--config " + std::string(KG_SOURCE_DIR) +
                           "/configs/tiny.yaml --set data.root=" + test::tiny_dataset().string() +
                           " --run-dir " + (dir.path / "run").string() + " --quiet";
  auto r = test::run_program("kgpose_train", args + " --set train.max_steps=1 --set eval.every_epochs=0");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(fs::exists(dir.path / "run" / "checkpoints" / "step-000000001"));
  // A second fresh run into the same directory is refused.
  r = test::run_program("kgpose_train", args + " --set train.max_steps=1");
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("--resume"), std::string::npos) << r.output;
  // --resume (auto) continues to step 2.
  r = test::run_program("kgpose_train", args + " --set train.max_steps=2 --set eval.every_epochs=0 --resume");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("resuming from"), std::string::npos) << r.output;
  EXPECT_EQ(model::find_latest_checkpoint(dir.path / "run"),
            dir.path / "run" / "checkpoints" / "step-000000002");
  EXPECT_EQ(read_metrics(dir.path / "run").size(), 2u);
}

}  // namespace
}  // namespace kg::train

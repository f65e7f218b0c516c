// predict_split / evaluate_model on a tiny synthetic dataset with an untrained tiny network, and kgpose_eval
// --checkpoint end to end (its BOP CSV scored again through --predictions must give the same report).
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <map>
#include <tuple>

#include <Eigen/Dense>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "core/atomic_file.h"
#include "core/autograd/grad_mode.h"
#include "data/image_io.h"
#include "data/ycb_meta.h"
#include "data/ycb_split.h"
#include "eval/bop_csv.h"
#include "eval/model_predict.h"
#include "model_fixture.h"

using namespace kg;
using namespace kg::eval;
namespace fs = std::filesystem;
namespace mt = kg::eval::model_test;

namespace {

size_t count_objects(const std::vector<FrameGt>& gt) {
  size_t n = 0;
  for (const FrameGt& f : gt) n += f.objects.size();
  return n;
}

void expect_rotation(const Eigen::Matrix3d& R, const std::string& what) {
  EXPECT_LT((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-5) << what;
  EXPECT_NEAR(R.determinant(), 1.0, 1e-5) << what;
}

// Copies the dataset root (small) so a test can damage a frame.
fs::path copy_root(const fs::path& dst) {
  fs::copy(mt::synth_root(), dst, fs::copy_options::recursive);
  return dst;
}

}  // namespace

TEST(PredictSplit, OneEntryPerFrameWithRotationsAndGroundTruth) {
  const mt::TinyModel& m = mt::tiny_model();
  m.net->train();  // predict_split must switch to eval and restore this
  const SplitPredictions p = predict_split(*m.net, m.cfg, "val");
  EXPECT_TRUE(m.net->is_training());
  m.net->eval();

  const std::vector<data::FrameId> val = data::read_split_list(mt::synth_root() / "image_sets" / "val.txt");
  ASSERT_EQ(p.ids.size(), val.size());
  ASSERT_EQ(p.gt.size(), val.size());
  ASSERT_EQ(p.predictions.size(), val.size());
  ASSERT_EQ(p.seconds.size(), val.size());
  EXPECT_EQ(p.depth_failures, 0);
  for (size_t i = 0; i < val.size(); ++i) {
    EXPECT_EQ(p.ids[i], val[i]);
    EXPECT_EQ(p.gt[i].frame, val[i].short_name());
    // Ground truth = the frame's meta.mat, in its order.
    const data::YcbMeta meta = data::read_ycb_meta(data::frame_paths(mt::synth_root(), val[i]).meta);
    ASSERT_EQ(p.gt[i].objects.size(), meta.cls_indexes.size());
    for (size_t k = 0; k < meta.cls_indexes.size(); ++k) {
      EXPECT_EQ(p.gt[i].objects[k].class_id, meta.cls_indexes[k]);
      EXPECT_LT((p.gt[i].objects[k].pose.t - meta.poses[k].col(3)).norm(), 1e-12);
      EXPECT_EQ(p.models.count(meta.cls_indexes[k]), 1u);
    }
    EXPECT_GT(p.seconds[i], 0.0);
    for (const PosePrediction& d : p.predictions[i]) {
      EXPECT_GE(d.class_id, 1);
      EXPECT_LE(d.class_id, 21);
      EXPECT_TRUE(d.pose.t.allFinite());
      EXPECT_GE(d.score, 0.0);
      EXPECT_LE(d.score, 1.0);
      expect_rotation(d.pose.R, p.gt[i].frame + " class " + std::to_string(d.class_id));
    }
  }
  // An untrained network still labels the points with some class: at least one detection overall.
  size_t detections = 0;
  for (const auto& f : p.predictions) detections += f.size();
  EXPECT_GT(detections, 0u);
}

TEST(PredictSplit, MaxFramesBatchesAndEvaluateModel) {
  const mt::TinyModel& m = mt::tiny_model();
  ModelPredictOptions opt;
  opt.max_frames = 3;
  opt.batch_size = 2;  // a full batch and a final batch of one
  const SplitPredictions p = predict_split(*m.net, m.cfg, "train", opt);
  ASSERT_EQ(p.ids.size(), 3u);
  const std::vector<data::FrameId> train =
      data::read_split_list(mt::synth_root() / "image_sets" / "train.txt");
  for (size_t i = 0; i < 3; ++i) EXPECT_EQ(p.ids[i], train[i]);

  const EvalSummary s = evaluate_model(*m.net, m.cfg, "train", opt);
  EXPECT_EQ(static_cast<size_t>(s.instances), count_objects(p.gt));
  const EvalSummary direct = evaluate_frames(p.gt, p.predictions, p.models);
  EXPECT_EQ(s.missed, direct.missed);
  EXPECT_NEAR(s.all.adds_auc, direct.all.adds_auc, 1e-9);

  ModelPredictOptions bad;
  bad.batch_size = 0;
  EXPECT_NE(kg::test::error_message([&] { predict_split(*m.net, m.cfg, "val", bad); }).find("batch size"),
            std::string::npos);
}

TEST(PredictSplit, FrameWithoutDepthCountsAsMisses) {
  kg::test::TempDir dir("eval_nodepth");
  const fs::path root = copy_root(dir.path / "root");
  const std::vector<data::FrameId> val = data::read_split_list(root / "image_sets" / "val.txt");
  const fs::path depth = data::frame_paths(root, val[0]).depth;
  data::write_depth_png(depth, cv::Mat::zeros(64, 80, CV_16UC1));
  model::Config cfg = mt::tiny_model().cfg;
  cfg.data.root = root.string();

  const SplitPredictions p = predict_split(*mt::tiny_model().net, cfg, "val");
  ASSERT_EQ(p.ids.size(), val.size());
  EXPECT_EQ(p.depth_failures, 1);
  ASSERT_EQ(p.depth_failure_messages.size(), 1u);
  EXPECT_NE(p.depth_failure_messages[0].find(depth.string()), std::string::npos)
      << p.depth_failure_messages[0];
  EXPECT_TRUE(p.predictions[0].empty());
  EXPECT_EQ(p.seconds[0], 0.0);
  const std::vector<InstanceScore> scores = score_frames(p.gt, p.predictions, p.models);
  for (size_t k = 0; k < p.gt[0].objects.size(); ++k) EXPECT_FALSE(scores[k].found);

  // Any other bad frame is an error naming the file, not a miss.
  const fs::path color = data::frame_paths(root, val[1]).color;
  fs::remove(color);
  const std::string msg = kg::test::error_message([&] { predict_split(*mt::tiny_model().net, cfg, "val"); });
  EXPECT_NE(msg.find(color.string()), std::string::npos) << msg;
}

TEST(PredictSplit, BopRowsCarryMillimetresAndTime) {
  SplitPredictions p;
  p.ids = {{48, 3}};
  PosePrediction d;
  d.class_id = 5;
  d.pose.t = {0.1, -0.02, 0.75};
  d.score = 0.4;
  p.predictions = {{d}};
  p.seconds = {0.25};
  const std::vector<BopEstimate> rows = to_bop_rows(p);
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(rows[0].scene_id, 48);
  EXPECT_EQ(rows[0].im_id, 3);
  EXPECT_EQ(rows[0].obj_id, 5);
  EXPECT_NEAR(rows[0].t_mm.z(), 750.0, 1e-9);
  EXPECT_EQ(rows[0].time, 0.25);
  p.ids = {{-1, 3}};
  EXPECT_NE(kg::test::error_message([&] { to_bop_rows(p); }).find("synthetic"), std::string::npos);
}

namespace {

void expect_same_metrics(const nlohmann::json& a, const nlohmann::json& b, const std::string& what) {
  for (const char* k : {"add_auc", "adds_auc", "addsym_auc", "adds_2cm"})
    EXPECT_NEAR(a[k].get<double>(), b[k].get<double>(), 1e-9) << what << " " << k;
}

}  // namespace

TEST(EvalCheckpoint, EndToEndAndCsvRoundTrip) {
  const mt::TinyModel& m = mt::tiny_model();
  kg::test::TempDir dir("eval_ck_main");
  const fs::path out = dir.path / "out";
  const mt::ProgramResult r = mt::run_program(
      "kgpose_eval", "--checkpoint " + mt::quoted(m.checkpoint) + " --split val --out " + mt::quoted(out) +
                         " --overlays " + mt::quoted(dir.path / "overlays"));
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_NE(r.output.find("ALL instances pooled"), std::string::npos) << r.output;
  for (const char* f : {"report.json", "report.csv", "curves.png", "predictions.csv"})
    EXPECT_TRUE(fs::exists(out / f)) << f << "\n" << r.output;

  size_t overlays = 0;
  for (const auto& e : fs::directory_iterator(dir.path / "overlays")) {
    if (e.path().extension() != ".png" || e.path().filename() == "contact_sheet.png") continue;
    ++overlays;
    // Prediction and ground truth side by side, each panel upscaled to at least 640 pixels (the frames: 80).
    EXPECT_GE(kg::data::read_png_size(e.path(), "overlay").width, 2 * 640) << e.path();
  }
  EXPECT_GT(overlays, 0u) << r.output;
  EXPECT_TRUE(fs::exists(dir.path / "overlays" / "contact_sheet.png")) << r.output;

  // The CSV holds exactly the in-process detections (same seed, same points), t in mm.
  const SplitPredictions p = predict_split(*m.net, m.cfg, "val");
  const std::vector<BopEstimate> rows = read_bop_csv(out / "predictions.csv");
  std::map<std::tuple<int, int, int>, const PosePrediction*> expect;
  for (size_t i = 0; i < p.ids.size(); ++i)
    for (const PosePrediction& d : p.predictions[i])
      expect[{p.ids[i].sequence, p.ids[i].frame, d.class_id}] = &d;
  ASSERT_EQ(rows.size(), expect.size());
  for (const BopEstimate& e : rows) {
    auto it = expect.find({e.scene_id, e.im_id, e.obj_id});
    ASSERT_NE(it, expect.end()) << "row of line " << e.line;
    EXPECT_LT((e.t_mm / 1000.0 - it->second->pose.t).norm(), 1e-6);
    EXPECT_LT((e.R - it->second->pose.R).cwiseAbs().maxCoeff(), 1e-6);
    EXPECT_GT(e.time, 0.0);
  }

  // The network's keypoint offsets are in the report (a CSV has none, below), 8 keypoints per class.
  const auto a0 = nlohmann::json::parse(read_text_file(out / "report.json"));
  ASSERT_TRUE(a0["kp_offsets"].is_object()) << a0.dump(1);
  EXPECT_EQ(a0["kp_offsets"]["per_keypoint_cm"].size(), 8u);
  EXPECT_GT(a0["kp_offsets"]["points"].get<int64_t>(), 0);
  // and its segmentation of the sampled points: every point counted once, percentages in range.
  ASSERT_TRUE(a0["segmentation"].is_object()) << a0.dump(1);
  EXPECT_GT(a0["segmentation"]["points"].get<int64_t>(), 0);
  const double acc = a0["segmentation"]["accuracy_pct"].get<double>();
  EXPECT_TRUE(acc >= 0 && acc <= 100) << acc;
  EXPECT_TRUE(a0["classes"][0]["segmentation"].is_object()) << a0["classes"][0].dump(1);
  EXPECT_TRUE(a0["classes"][0]["orientation"].contains("pred_yaw_spread_deg"));
  EXPECT_NE(r.output.find("orientation diagnostics"), std::string::npos) << r.output;

  // Scoring the written CSV through --predictions gives the same report.
  const fs::path again = dir.path / "again.json";
  const mt::ProgramResult r2 = mt::run_program(
      "kgpose_eval", "--predictions " + mt::quoted(out / "predictions.csv") + " --dataset " +
                         mt::quoted(mt::synth_root()) + " --split val --out " + mt::quoted(again));
  ASSERT_EQ(r2.rc, 0) << r2.output;
  const auto a = nlohmann::json::parse(read_text_file(out / "report.json"));
  const auto b = nlohmann::json::parse(read_text_file(again));
  ASSERT_EQ(a["classes"].size(), b["classes"].size());
  for (size_t i = 0; i < a["classes"].size(); ++i) {
    EXPECT_EQ(a["classes"][i]["id"], b["classes"][i]["id"]);
    EXPECT_EQ(a["classes"][i]["instances"], b["classes"][i]["instances"]);
    expect_same_metrics(a["classes"][i], b["classes"][i], "class " + std::to_string(i));
  }
  expect_same_metrics(a["mean"], b["mean"], "mean");
  expect_same_metrics(a["all"], b["all"], "all");
  EXPECT_EQ(a["orientation"]["rotation_found"], b["orientation"]["rotation_found"]);
  if (a["orientation"]["median_r_shape_deg"].is_number()) {
    EXPECT_NEAR(a["orientation"]["median_r_shape_deg"].get<double>(),
                b["orientation"]["median_r_shape_deg"].get<double>(), 1e-3);
  }
  EXPECT_TRUE(b["kp_offsets"].is_null());
  EXPECT_TRUE(b["segmentation"].is_null());
  EXPECT_EQ(static_cast<size_t>(a["protocol"]["instances"].get<int64_t>()), count_objects(p.gt));

  // And the in-process evaluation agrees with the program's.
  const EvalSummary s = evaluate_frames(p.gt, p.predictions, p.models);
  EXPECT_NEAR(a["all"]["adds_auc"].get<double>(), s.all.adds_auc, 1e-6);
  EXPECT_NEAR(a["all"]["addsym_auc"].get<double>(), s.all.addsym_auc, 1e-6);
}

TEST(EvalCheckpoint, UntrainedIsTheNetworkTrainingStartsFrom) {
  kg::test::TempDir dir("eval_untrained");
  const model::Config cfg = mt::tiny_config();
  const fs::path yaml = dir.path / "tiny.yaml";
  write_text_atomically(yaml, model::config_to_yaml(cfg));
  // The same network, saved as a checkpoint, must score the same.
  const model::LoadedModel u = model::untrained_model(cfg);
  EXPECT_EQ(u.step, 0);
  model::Checkpoint ck;
  ck.model = u.net->state_dict();
  ck.state.config_yaml = model::config_to_yaml(cfg);
  model::save_checkpoint(dir.path / "ck", ck);
  const fs::path a = dir.path / "untrained.json", b = dir.path / "ck.json";
  const mt::ProgramResult ru = mt::run_program(
      "kgpose_eval", "--untrained --config " + mt::quoted(yaml) + " --split val --out " + mt::quoted(a));
  ASSERT_EQ(ru.rc, 0) << ru.output;
  EXPECT_NE(ru.output.find("untrained network of"), std::string::npos) << ru.output;
  const mt::ProgramResult rc = mt::run_program(
      "kgpose_eval", "--checkpoint " + mt::quoted(dir.path / "ck") + " --split val --out " + mt::quoted(b));
  ASSERT_EQ(rc.rc, 0) << rc.output;
  const auto ja = nlohmann::json::parse(read_text_file(a)), jb = nlohmann::json::parse(read_text_file(b));
  expect_same_metrics(ja["all"], jb["all"], "all");
  expect_same_metrics(ja["mean"], jb["mean"], "mean");
  EXPECT_EQ(ja["protocol"]["instances"], jb["protocol"]["instances"]);
  // A different seed is a different network.
  const model::LoadedModel other =
      model::untrained_model(mt::tiny_config({"train.seed=" + std::to_string(cfg.train.seed + 1)}));
  bool differs = false;
  const auto om = other.net->state_dict();
  for (const auto& [k, t] : ck.model) {
    if (t.dtype() != kg::DType::f32 || differs) continue;
    const kg::Tensor x = t.contiguous(), y = om.at(k).contiguous();
    differs =
        std::memcmp(x.data<float>(), y.data<float>(), sizeof(float) * static_cast<size_t>(x.numel())) != 0;
  }
  EXPECT_TRUE(differs) << "another train.seed should initialise other weights";

  const mt::ProgramResult no_cfg =
      mt::run_program("kgpose_eval", "--untrained --dataset " + mt::quoted(mt::synth_root()));
  EXPECT_EQ(no_cfg.rc, 1);
  EXPECT_NE(no_cfg.output.find("--untrained needs --config"), std::string::npos) << no_cfg.output;
  const mt::ProgramResult both =
      mt::run_program("kgpose_eval", "--untrained --config " + mt::quoted(yaml) + " --checkpoint " +
                                         mt::quoted(dir.path / "ck"));
  EXPECT_EQ(both.rc, 1);
  EXPECT_NE(both.output.find("exactly one of"), std::string::npos) << both.output;
}

TEST(EvalCheckpoint, MaxFramesConfigAndErrors) {
  const mt::TinyModel& m = mt::tiny_model();
  kg::test::TempDir dir("eval_ck_err");
  // --config supplies the dataset settings, --max-frames a prefix of the split.
  const fs::path cfg_file = dir.path / "eval.yaml";
  write_text_atomically(cfg_file, "data:\n  root: " + mt::synth_root().string() + "\neval:\n  split: val\n");
  const fs::path json = dir.path / "one.json";
  const mt::ProgramResult r = mt::run_program("kgpose_eval", "--config " + mt::quoted(cfg_file) +
                                                                 " --checkpoint " + mt::quoted(m.checkpoint) +
                                                                 " --max-frames 1 --out " + mt::quoted(json));
  ASSERT_EQ(r.rc, 0) << r.output;
  const std::vector<data::FrameId> val = data::read_split_list(mt::synth_root() / "image_sets" / "val.txt");
  const data::YcbMeta meta = data::read_ycb_meta(data::frame_paths(mt::synth_root(), val[0]).meta);
  const auto j = nlohmann::json::parse(read_text_file(json));
  EXPECT_EQ(j["protocol"]["instances"].get<size_t>(), meta.cls_indexes.size()) << j.dump();
  EXPECT_NE(r.output.find("note: "), std::string::npos) << "the tiny network differs from the defaults\n"
                                                        << r.output;

  const fs::path missing = dir.path / "no_such_checkpoint";
  const mt::ProgramResult e = mt::run_program("kgpose_eval", "--checkpoint " + mt::quoted(missing));
  EXPECT_EQ(e.rc, 1) << e.output;
  EXPECT_NE(e.output.find(missing.string()), std::string::npos) << e.output;
  EXPECT_EQ(e.output.find("not available"), std::string::npos) << e.output;

  const mt::ProgramResult two =
      mt::run_program("kgpose_eval", "--checkpoint " + mt::quoted(m.checkpoint) + " --gt --dataset " +
                                         mt::quoted(mt::synth_root()));
  EXPECT_EQ(two.rc, 1);
  EXPECT_NE(two.output.find("exactly one of"), std::string::npos) << two.output;
}

// kgpose_eval end to end, as a subprocess on a tiny YCB-Video-layout root built with the data layer's
// writers.
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>

#include <sys/wait.h>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>

#include "data/atomic_file.h"
#include "eval/bop_predictions.h"
#include "tiny_root.h"

using namespace kg::eval;
namespace fs = std::filesystem;

namespace {

struct RunResult {
  int rc = -1;
  std::string output;  // stdout + stderr
};

RunResult run_eval(const std::string& args) {
  const std::string cmd = std::string(KG_BIN_DIR) + "/kgpose_eval " + args + " 2>&1";
  RunResult r;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (p == nullptr) return r;
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof(buf), p)) > 0) r.output.append(buf, n);
  const int status = ::pclose(p);
  r.rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

class EvalMain : public ::testing::Test {
 protected:
  void SetUp() override {
    root = dir.path / "ycb";
    test::write_tiny_root(root);
  }
  std::string q(const fs::path& p) const { return "'" + p.string() + "'"; }
  test::TempDir dir{"main"};
  fs::path root;
};

void expect_all_100(const nlohmann::json& m, const std::string& what) {
  for (const char* k : {"add_auc", "adds_auc", "addsym_auc", "adds_2cm"}) {
    EXPECT_NEAR(m[k].get<double>(), 100.0, 1e-9) << what << " " << k;
  }
}

}  // namespace

TEST_F(EvalMain, GroundTruthAgainstItselfGives100) {
  const fs::path json = dir.path / "gt.json", csv = dir.path / "gt.csv", png = dir.path / "curves.png";
  const RunResult r = run_eval("--gt --dataset " + q(root) + " --out " + q(json) + " --csv " + q(csv) +
                               " --curves " + q(png));
  ASSERT_EQ(r.rc, 0) << r.output;
  const auto j = nlohmann::json::parse(kg::data::read_text_file(json));
  ASSERT_EQ(j["classes"].size(), 4u);
  int instances = 0;
  for (const auto& c : j["classes"]) {
    expect_all_100(c, c["name"].get<std::string>());
    instances += c["instances"].get<int>();
  }
  EXPECT_EQ(instances, 8);
  expect_all_100(j["mean"], "mean");
  expect_all_100(j["all"], "all");
  EXPECT_NE(r.output.find("ALL instances pooled"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("100.00"), std::string::npos);
  EXPECT_TRUE(fs::exists(csv));
  EXPECT_GT(fs::file_size(png), 1000u);

  // The FFB6D list form (`data/0048/000001`) through --split test, pooled row only.
  kg::data::write_split_list(root / "test_data_list.txt", {{48, 2}, {50, 7}}, true);
  const RunResult t = run_eval("--gt --dataset " + q(root) + " --split test --out " + q(json));
  ASSERT_EQ(t.rc, 0) << t.output;
  const auto jt = nlohmann::json::parse(kg::data::read_text_file(json));
  expect_all_100(jt["all"], "all (test list)");
  EXPECT_EQ(jt["protocol"]["instances"], 5);
}

// Perturbed, missing, duplicated and spurious predictions: the program's JSON equals in-memory scoring of the
// same predictions, and the extras are reported.
TEST_F(EvalMain, PredictionsFileMatchesInMemoryScoring) {
  const DatasetGt gt = load_dataset_gt(root, "keyframe");
  const ModelSet models = load_model_set(root, gt_class_ids(gt));
  std::vector<BopEstimate> rows;
  std::vector<std::vector<PosePrediction>> expected(gt.frames.size());
  for (size_t f = 0; f < gt.frames.size(); ++f) {
    const double time = 0.05 + 0.01 * static_cast<double>(f);
    for (size_t k = 0; k < gt.gt[f].objects.size(); ++k) {
      const GtObject& o = gt.gt[f].objects[k];
      if (f == 1 && k == 1) continue;  // 0048/000002 class 5: missed
      PosePrediction p;
      p.class_id = o.class_id;
      p.pose.R =
          o.pose.R *
          Eigen::AngleAxisd(0.05 * (1 + static_cast<double>(k)), Eigen::Vector3d::UnitY()).toRotationMatrix();
      p.pose.t = o.pose.t + Eigen::Vector3d(0.004 * static_cast<double>(f), 0.002, 0.0);
      p.score = 0.9;
      expected[f].push_back(p);
      BopEstimate e;
      e.scene_id = gt.frames[f].sequence;
      e.im_id = gt.frames[f].frame;
      e.obj_id = p.class_id;
      e.score = p.score;
      e.R = p.pose.R;
      e.t_mm = p.pose.t * 1000.0;
      e.time = time;
      rows.push_back(e);
      // A lower-scored duplicate far away must be ignored.
      BopEstimate dup = e;
      dup.score = 0.1;
      dup.t_mm.z() += 300.0;
      rows.push_back(dup);
    }
    // An object that is not in this frame: ignored by the protocol.
    BopEstimate extra = rows.back();
    extra.obj_id = 21;
    rows.push_back(extra);
  }
  const fs::path preds = dir.path / "kgpose_ycbv-test.csv", json = dir.path / "r.json";
  write_bop_csv(preds, rows);
  for (const char* sym : {"ycb", "bop"}) {
    const RunResult r = run_eval("--predictions " + q(preds) + " --dataset " + q(root) + " --out " + q(json) +
                                 " --symmetric " + sym + " --overlays " + q(dir.path / "ov"));
    ASSERT_EQ(r.rc, 0) << r.output;
    EXPECT_NE(r.output.find("highest score is kept"), std::string::npos) << r.output;
    EXPECT_NE(r.output.find("not in their image's ground truth"), std::string::npos) << r.output;
    const EvalSummary want = evaluate_frames(gt.gt, expected, models, parse_symmetric_set(sym));
    const auto j = nlohmann::json::parse(kg::data::read_text_file(json));
    EXPECT_EQ(j["protocol"]["symmetric_set"], sym);
    EXPECT_EQ(j["protocol"]["missed"], 1);
    EXPECT_NEAR(j["all"]["adds_auc"].get<double>(), want.all.adds_auc, 1e-9);
    EXPECT_NEAR(j["all"]["addsym_auc"].get<double>(), want.all.addsym_auc, 1e-9);
    EXPECT_NEAR(j["all"]["add_auc"].get<double>(), want.all.add_auc, 1e-9);
    EXPECT_NEAR(j["mean"]["addsym_auc"].get<double>(), want.mean.addsym_auc, 1e-9);
    EXPECT_LT(j["all"]["add_auc"].get<double>(), 100.0);
    ASSERT_EQ(j["classes"].size(), want.classes.size());
    for (size_t c = 0; c < want.classes.size(); ++c) {
      EXPECT_NEAR(j["classes"][c]["adds_2cm"].get<double>(), want.classes[c].metrics.adds_2cm, 1e-9);
    }
  }
  // One overlay per frame with predictions (4) and the contact sheet.
  EXPECT_EQ(std::distance(fs::directory_iterator(dir.path / "ov"), fs::directory_iterator{}), 5);
  EXPECT_TRUE(fs::exists(dir.path / "ov" / "contact_sheet.png"));
}

TEST_F(EvalMain, ImageNotInSplitIsAnErrorWithLine) {
  const fs::path preds = dir.path / "p.csv";
  std::ofstream(preds) << "scene_id,im_id,obj_id,score,R,t,time\n"
                       << "48,1,1,1,1 0 0 0 1 0 0 0 1,0 0 800,0.1\n"
                       << "48,3,1,1,1 0 0 0 1 0 0 0 1,0 0 800,0.1\n";
  const RunResult r = run_eval("--predictions " + q(preds) + " --dataset " + q(root));
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find("p.csv:3:"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("scene_id 48 im_id 3 is not in split 'keyframe'"), std::string::npos) << r.output;
}

TEST_F(EvalMain, MissingDatasetPartsAreNamed) {
  RunResult r = run_eval("--gt --dataset " + q(dir.path / "nope"));
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find("nope"), std::string::npos) << r.output;

  r = run_eval("--gt --dataset " + q(root) + " --split val");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find("val"), std::string::npos) << r.output;

  fs::remove(root / "models" / "024_bowl" / "points.xyz");
  r = run_eval("--gt --dataset " + q(root));
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find("024_bowl/points.xyz"), std::string::npos) << r.output;

  fs::remove(root / "data" / "0050" / "000008-meta.mat");
  r = run_eval("--gt --dataset " + q(root));
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find("0050/000008-meta.mat"), std::string::npos) << r.output;
}

// Model evaluation itself is tested in test_model_predict.cpp; here only the mode checks.
TEST_F(EvalMain, MissingCheckpointAndNoModeAreErrors) {
  const fs::path missing = dir.path / "runs" / "x";
  const RunResult r =
      run_eval("--config configs/ycb.yaml --checkpoint " + q(missing) + " --dataset " + q(root));
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find(missing.string()), std::string::npos) << r.output;
  const RunResult none = run_eval("--dataset " + q(root));
  EXPECT_EQ(none.rc, 1);
  EXPECT_NE(none.output.find("exactly one of --checkpoint DIR, --untrained, --predictions"),
            std::string::npos)
      << none.output;
  // The oracle changes the network's input: with a predictions file it would be silently ignored.
  const RunResult oracle = run_eval("--gt --gt-segments --dataset " + q(root));
  EXPECT_EQ(oracle.rc, 1);
  EXPECT_NE(oracle.output.find("--gt-segments needs --checkpoint DIR"), std::string::npos) << oracle.output;
}

// The trainer's path: models already loaded as data::ObjectModelSet, ground truth in memory, no files
// written.
TEST_F(EvalMain, InMemoryScoringFromObjectModelSet) {
  const DatasetGt gt = load_dataset_gt(root, "keyframe");
  kg::data::ModelPaths paths;
  paths.root = root;
  const kg::data::ObjectModelSet loaded(paths, gt_class_ids(gt));
  const ModelSet models = make_model_set(loaded, gt_class_ids(gt));
  std::vector<std::vector<PosePrediction>> preds(gt.frames.size());
  for (size_t f = 0; f < gt.frames.size(); ++f)
    for (const GtObject& o : gt.gt[f].objects) preds[f].push_back({o.class_id, o.pose, 1.0});
  const EvalSummary s = evaluate_frames(gt.gt, preds, models);
  EXPECT_NEAR(s.all.adds_auc, 100.0, 1e-9);
  EXPECT_NEAR(s.mean.addsym_auc, 100.0, 1e-9);
  EXPECT_EQ(s.instances, 8);
  // Every prediction of class 20 missing: that class scores 0 and the pooled row drops by its share.
  for (auto& f : preds) std::erase_if(f, [](const PosePrediction& p) { return p.class_id == 20; });
  const EvalSummary m = evaluate_frames(gt.gt, preds, models);
  EXPECT_EQ(m.missed, 2);
  EXPECT_NEAR(m.all.adds_auc, 75.0, 1e-9);
  EXPECT_NEAR(m.mean.adds_auc, 75.0, 1e-9);
  EXPECT_THROW(make_model_set(loaded, {2}), kg::Error);
}

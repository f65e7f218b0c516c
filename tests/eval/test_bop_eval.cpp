// kgpose_eval on a BOP root written by kgpose_synth --format bop: the ground truth scores 100, a network is
// scored on the test split's targets, and overlays are drawn from the BOP colour images.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "data/atomic_file.h"
#include "eval/dataset_gt.h"
#include "model_fixture.h"

namespace {

namespace fs = std::filesystem;
using kg::test::TempDir;

using kg::eval::model_test::run_program;

class BopEval : public ::testing::Test {
 protected:
  void SetUp() override {
    root = dir.path / "bop";
    kg::test::make_tiny_synth_dataset(root, 3, kg::data::synth::SynthFormat::Bop);
  }
  TempDir dir{"bop_eval"};
  fs::path root;
};

TEST_F(BopEval, GroundTruthReadFromTheSceneFilesScores100) {
  const kg::eval::DatasetGt gt = kg::eval::load_dataset_gt(root, "test");
  EXPECT_TRUE(gt.bop);
  ASSERT_EQ(gt.frames.size(), 2u);  // the images of test_targets_bop19.json
  EXPECT_EQ(gt.frames[0].sequence, 2);
  EXPECT_EQ(gt.gt[0].objects.size(), 2u);
  EXPECT_EQ(gt.colour[0], root / "test" / "000002" / "rgb" / "000001.png");
  const fs::path json = dir.path / "gt.json";
  const auto r =
      run_program("kgpose_eval", "--gt --dataset " + root.string() + " --split test --out " + json.string());
  ASSERT_EQ(r.rc, 0) << r.output;
  const auto j = nlohmann::json::parse(kg::data::read_text_file(json));
  EXPECT_NEAR(j["all"]["adds_auc"].get<double>(), 100.0, 1e-9);
  EXPECT_EQ(j["protocol"]["instances"], 4);
}

TEST_F(BopEval, ANetworkIsScoredOnTheTargetsWithOverlays) {
  const fs::path out = dir.path / "out", overlays = dir.path / "overlays";
  const auto r = run_program("kgpose_eval", "--untrained --config " + std::string(KG_SOURCE_DIR) +
                                                "/configs/tiny.yaml --dataset " + root.string() +
                                                " --split test --out " + out.string() + " --overlays " +
                                                overlays.string());
  ASSERT_EQ(r.rc, 0) << r.output;
  const auto j = nlohmann::json::parse(kg::data::read_text_file(out / "report.json"));
  EXPECT_EQ(j["protocol"]["instances"], 4);
  EXPECT_TRUE(fs::exists(overlays / "contact_sheet.png")) << r.output;
  EXPECT_TRUE(fs::exists(out / "curves_per_class.png")) << r.output;
  EXPECT_TRUE(fs::exists(overlays / "0002_000001.png")) << r.output;
}

}  // namespace

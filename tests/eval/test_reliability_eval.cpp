// Reliability of evaluation and inference (issue 28): label ids, ground truth that is not a rotation or not
// in metres, empty or huge BOP CSVs, a BOM, thread counts and bounds of kgpose_eval / kgpose_infer options.
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <functional>
#include <string>

#include <sys/wait.h>

#include "eval/baseline.h"
#include "eval/bop_csv.h"
#include "eval/dataset_gt.h"
#include "model_fixture.h"
#include "tiny_root.h"

namespace kg::eval {
namespace {

namespace fs = std::filesystem;
namespace mt = model_test;
using kg::test::error_message;

std::string error_of(const std::function<void()>& f) { return error_message(f); }

// Runs KG_BIN_DIR/<program> with `env` settings (VAR=value ...) in its environment.
mt::ProgramResult run_with_env(const std::string& env, const std::string& program, const std::string& args) {
  return mt::run_command("env " + env + " " + std::string(KG_BIN_DIR) + "/" + program + " " + args + " 2>&1");
}

// ---- Silent 6: one validation of label ids, shared by the baseline and the dataset reader ----

TEST(ReliabilityBaseline, ALabelIdBeyondTheClassesIsAnErrorNamingTheFile) {
  test::TempDir dir("rel_baseline");
  const data::FrameId id{3, 1};
  const data::FramePaths p = data::frame_paths(dir.path, id);
  fs::create_directories(p.meta.parent_path());
  data::YcbMeta meta;
  meta.cls_indexes = {2};
  data::Pose34 P = data::Pose34::Zero();
  P.leftCols<3>().setIdentity();
  P(2, 3) = 0.8;
  meta.poses = {P};
  meta.K << 500, 0, 80, 0, 500, 60, 0, 0, 1;
  meta.has_intrinsic = true;
  data::write_ycb_meta(p.meta, meta);
  cv::Mat label(120, 160, CV_8UC1, cv::Scalar(0)), depth(120, 160, CV_16UC1, cv::Scalar(8000));
  label(cv::Rect(10, 20, 30, 10)).setTo(255);
  data::write_label_png(p.label, label);
  data::write_depth_png(p.depth, depth);
  data::write_color_png(p.color, cv::Mat(120, 160, CV_8UC3, cv::Scalar(1, 2, 3)));
  data::write_split_list(dir.path / "list.txt", {id}, true);
  const std::string msg = error_of([&] { centroid_baseline(dir.path, "list.txt"); });
  EXPECT_NE(msg.find("holds class id 255, expected 0..21"), std::string::npos) << msg;
  EXPECT_NE(msg.find(p.label.string()), std::string::npos) << msg;
  // The dataset reader (kgpose_data inspect, training) gives the same message.
  EXPECT_EQ(error_of([&] { data::read_raw_frame(dir.path, id, {0, 0}); }), msg);
}

// ---- Silent 7: ground truth that is not a rotation or not in metres ----

TEST(ReliabilityGroundTruth, AScaledRotationOrMillimetreModelIsAnErrorNamingTheFile) {
  test::TempDir dir("rel_gt");
  const fs::path root = dir.path / "ycb";
  test::write_tiny_root(root);
  EXPECT_NO_THROW(load_dataset_gt(root, "keyframe"));
  // R x 5 in one meta file.
  const fs::path meta_path = data::frame_paths(root, {48, 2}).meta;
  data::YcbMeta meta = data::read_ycb_meta(meta_path);
  const data::YcbMeta good = meta;
  meta.poses[1].leftCols<3>() *= 5.0;
  data::write_ycb_meta(meta_path, meta);
  std::string msg = error_of([&] { load_dataset_gt(root, "keyframe"); });
  EXPECT_NE(msg.find(meta_path.string()), std::string::npos) << msg;
  EXPECT_NE(msg.find("pose 1 (class 5) is not a rotation"), std::string::npos) << msg;
  // Translations in millimetres.
  meta = good;
  meta.poses[0].col(3) *= 1000.0;
  data::write_ycb_meta(meta_path, meta);
  msg = error_of([&] { load_dataset_gt(root, "keyframe"); });
  EXPECT_NE(msg.find("m from the camera"), std::string::npos) << msg;
  data::write_ycb_meta(meta_path, good);
  // points.xyz in millimetres, and one point at 1e30.
  data::ModelPaths paths;
  paths.root = root;
  const fs::path pts = paths.points(13);
  const data::Points3 m = data::read_xyz_file(pts);
  data::write_xyz_file(pts, m * 1000.0);
  msg = error_of([&] { load_model_set(root, {1, 13}); });
  EXPECT_NE(msg.find(pts.string()), std::string::npos) << msg;
  EXPECT_NE(msg.find("millimetres"), std::string::npos) << msg;
  data::Points3 far = m;
  far(3, 1) = 1e30;
  data::write_xyz_file(pts, far);
  msg = error_of([&] { load_model_set(root, {13}); });
  EXPECT_NE(msg.find(pts.string() + ":4: coordinate beyond"), std::string::npos) << msg;
}

TEST(ReliabilityEvalMain, GtWithABadRotationNamesTheMetaFileNotATemporaryCsv) {
  test::TempDir dir("rel_gt_cli");
  const fs::path root = dir.path / "ycb";
  test::write_tiny_root(root);
  const fs::path meta_path = data::frame_paths(root, {50, 7}).meta;
  data::YcbMeta meta = data::read_ycb_meta(meta_path);
  meta.poses[0].leftCols<3>() *= 5.0;
  data::write_ycb_meta(meta_path, meta);
  const auto r = mt::run_program("kgpose_eval", "--gt --dataset " + mt::quoted(root));
  EXPECT_EQ(r.rc, 1) << r.output;
  EXPECT_NE(r.output.find(meta_path.string()), std::string::npos) << r.output;
  EXPECT_EQ(r.output.find("kgpose_eval_gt_"), std::string::npos) << r.output;
  // User-facing errors carry no source location (KG_DEBUG_ERRORS=1 asks for it).
  EXPECT_EQ(r.output.find(".cpp:"), std::string::npos) << r.output;
  const auto d = run_with_env("KG_DEBUG_ERRORS=1", "kgpose_eval", "--gt --dataset " + mt::quoted(root));
  EXPECT_EQ(d.rc, 1) << d.output;
  EXPECT_NE(d.output.find(".cpp:"), std::string::npos) << d.output;
}

// ---- Silent 11: empty CSVs, huge lines, a byte-order mark ----

TEST(ReliabilityEvalMain, AnEmptyOrHeaderOnlyCsvIsAnErrorUnlessAllowed) {
  test::TempDir dir("rel_empty");
  const fs::path root = dir.path / "ycb";
  test::write_tiny_root(root);
  const fs::path empty = dir.path / "empty.csv", header = dir.path / "header.csv";
  std::ofstream(empty).flush();
  std::ofstream(header) << "scene_id,im_id,obj_id,score,R,t,time\n";
  for (const fs::path& f : {empty, header}) {
    auto r =
        mt::run_program("kgpose_eval", "--predictions " + mt::quoted(f) + " --dataset " + mt::quoted(root));
    EXPECT_EQ(r.rc, 1) << r.output;
    EXPECT_NE(r.output.find(f.string() + " holds no prediction row"), std::string::npos) << r.output;
    EXPECT_NE(r.output.find("--allow-empty"), std::string::npos) << r.output;
    r = mt::run_program("kgpose_eval", "--predictions " + mt::quoted(f) + " --dataset " + mt::quoted(root) +
                                           " --allow-empty");
    EXPECT_EQ(r.rc, 0) << r.output;
  }
}

TEST(ReliabilityBopCsv, HugeFieldsAreClippedInMessagesAndABomIsSkipped) {
  const std::string huge(6 << 20, '7');
  std::string msg = error_of([&] { parse_bop_csv("1,1,1,1," + huge + ",0 0 0,-1\n", "big.csv"); });
  EXPECT_NE(msg.find("big.csv:1: field R"), std::string::npos) << msg.substr(0, 200);
  EXPECT_NE(msg.find("(6291456 characters)"), std::string::npos) << msg.substr(0, 200);
  EXPECT_LT(msg.size(), 400u);
  msg = error_of([&] { parse_bop_csv("1,1,1,x" + huge + ",1 0 0 0 1 0 0 0 1,0 0 0,-1\n", "big.csv"); });
  EXPECT_LT(msg.size(), 400u) << msg.substr(0, 200);
  const std::string row = "48,1,1,0.5,1 0 0 0 1 0 0 0 1,1 2 3,-1\n";
  const auto rows = parse_bop_csv("\xEF\xBB\xBFscene_id,im_id,obj_id,score,R,t,time\n" + row, "bom.csv");
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(rows[0].scene_id, 48);
  EXPECT_EQ(parse_bop_csv("\xEF\xBB\xBF" + row, "bom.csv").size(), 1u);
}

// ---- Crashes 2 and silent 12: thread counts and --recalibrate-bn are bounded ----

TEST(ReliabilityEvalMain, HugeThreadCountsAndRecalibrationAreRefused) {
  test::TempDir dir("rel_threads");
  const fs::path root = dir.path / "ycb";
  test::write_tiny_root(root);
  auto r = mt::run_program("kgpose_eval", "--gt --dataset " + mt::quoted(root) + " --threads 100000");
  EXPECT_EQ(r.rc, 1) << r.output;
  EXPECT_NE(r.output.find("--threads = 100000: expected 0..1024"), std::string::npos) << r.output;
  r = mt::run_program(
      "kgpose_eval", "--checkpoint " + mt::quoted(mt::tiny_model().checkpoint) + " --recalibrate-bn 1000000");
  EXPECT_EQ(r.rc, 1) << r.output;
  EXPECT_NE(r.output.find("--recalibrate-bn 1000000: at most 10000"), std::string::npos) << r.output;
  // OMP_NUM_THREADS far beyond the bound is clamped with a warning (GOMP crashed on it).
  r = run_with_env("OMP_NUM_THREADS=100000", "kgpose_eval", "--gt --dataset " + mt::quoted(root));
  EXPECT_EQ(r.rc, 0) << r.output;
  EXPECT_NE(r.output.find("using at most 1024"), std::string::npos) << r.output;
}

// ---- Silent 5 and crashes 2: kgpose_infer's options ----

TEST(ReliabilityInferMain, BadOptionsAndIntrinsicsAreNamed) {
  test::TempDir dir("rel_infer");
  const fs::path color = dir.path / "c.png", depth = dir.path / "d.png";
  data::write_color_png(color, cv::Mat(64, 80, CV_8UC3, cv::Scalar(9, 9, 9)));
  data::write_depth_png(depth, cv::Mat(64, 80, CV_16UC1, cv::Scalar(8000)));
  const std::string base = "--checkpoint " + mt::quoted(mt::tiny_model().checkpoint) + " --color " +
                           mt::quoted(color) + " --depth " + mt::quoted(depth);
  const std::pair<std::string, std::string> cases[] = {
      {" --intrinsics 100,100,40,32 --threads 100000", "--threads = 100000"},
      {" --intrinsics 100,100,40,32 --seed -1", "--seed must be >= 0"},
      {" --intrinsics 100,100,40,32 --min-points -1", "--min-points must be >= 1"},
      {" --intrinsics 100,100,40,32 --models /nonexistent", "--models /nonexistent: no folder"},
      {" --intrinsics 100,100,-5000,32", "principal point (cx, cy) = (-5000, 32)"},
  };
  for (const auto& [args, expect] : cases) {
    const auto r = mt::run_program("kgpose_infer", base + args);
    EXPECT_EQ(r.rc, 1) << args << "\n" << r.output;
    EXPECT_NE(r.output.find(expect), std::string::npos) << args << "\n" << r.output;
  }
}

}  // namespace
}  // namespace kg::eval

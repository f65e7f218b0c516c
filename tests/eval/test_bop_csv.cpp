// BOP results CSV: exact write → read round trip, and every bad-input case reported with its line number.
#include <gtest/gtest.h>

#include <cstring>

#include <Eigen/Geometry>

#include "core/check.h"
#include "eval/bop_csv.h"
#include "tiny_root.h"

using namespace kg::eval;

namespace {

BopEstimate row(int scene, int im, int obj, double score, double time) {
  BopEstimate e;
  e.scene_id = scene;
  e.im_id = im;
  e.obj_id = obj;
  e.score = score;
  e.R = Eigen::AngleAxisd(0.1 * obj + 0.37 * im, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  e.t_mm = Eigen::Vector3d(12.345678901234 * obj, -7.25, 812.0000001 + im);
  e.time = time;
  return e;
}

const char* kGood = "48,1,1,0.9,1 0 0 0 1 0 0 0 1,10 20 800,0.08\n";

// Expects parse_bop_csv(text) to throw an error that contains every needle.
void expect_error(const std::string& text, const std::vector<std::string>& needles,
                  const BopReadOptions& opt = {}) {
  try {
    parse_bop_csv(text, "preds.csv", opt);
    FAIL() << "no error for:\n" << text;
  } catch (const kg::Error& e) {
    const std::string msg = e.what();
    for (const std::string& n : needles)
      EXPECT_NE(msg.find(n), std::string::npos) << "missing '" << n << "' in: " << msg;
  }
}

}  // namespace

TEST(BopCsv, WriteReadRoundTripIsExact) {
  kg::eval::test::TempDir dir("bopcsv");
  const std::vector<BopEstimate> rows = {row(48, 1, 1, 0.93, 0.081), row(48, 1, 13, 0.5, 0.081),
                                         row(59, 2880, 21, -3.25e-7, -1), row(50, 7, 5, 1e300, 12.5)};
  const auto path = dir.path / "kgpose_ycbv-test.csv";
  write_bop_csv(path, rows);
  const std::vector<BopEstimate> back = read_bop_csv(path);
  ASSERT_EQ(back.size(), rows.size());
  for (size_t i = 0; i < rows.size(); ++i) {
    EXPECT_EQ(back[i].scene_id, rows[i].scene_id);
    EXPECT_EQ(back[i].im_id, rows[i].im_id);
    EXPECT_EQ(back[i].obj_id, rows[i].obj_id);
    EXPECT_EQ(back[i].score, rows[i].score);
    EXPECT_EQ(back[i].R, rows[i].R) << "row " << i;  // bit-exact: shortest round-trip formatting
    EXPECT_EQ(back[i].t_mm, rows[i].t_mm);
    EXPECT_EQ(back[i].time, rows[i].time);
    EXPECT_EQ(back[i].line, static_cast<int>(i) + 2);  // header is line 1
  }
  // No temp file is left next to the target.
  int files = 0;
  for (const auto& p : std::filesystem::directory_iterator(dir.path)) files += p.is_regular_file();
  EXPECT_EQ(files, 1);
}

TEST(BopCsv, ReadsBopToolkitStyleText) {
  const std::string text =
      "scene_id,im_id,obj_id,score,R,t,time\r\n"
      "48,1,1,0.93,1 0 0 0 1 0 0 0 1,1.5 -2 800,0.081\r\n"
      "\n"
      "48, 1 ,2, 1e-3 ,0 -1 0 1 0 0 0 0 1,0 0 +900,0.0812\r\n";
  const auto rows = parse_bop_csv(text, "x.csv");
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[1].line, 4);
  EXPECT_EQ(rows[1].R(0, 1), -1.0);  // row-wise
  EXPECT_EQ(rows[1].R(1, 0), 1.0);
  EXPECT_DOUBLE_EQ(to_pose(rows[0]).t.z(), 0.8);  // mm → m
  EXPECT_EQ(parse_bop_csv("", "empty.csv").size(), 0u);
  EXPECT_EQ(parse_bop_csv(std::string(kGood).substr(0, std::strlen(kGood) - 1), "x.csv").size(), 1u);
}

TEST(BopCsv, WrongColumnCountNamesLine) {
  expect_error(std::string(kGood) + "48,2,1,0.9,1 0 0 0 1 0 0 0 1,10 20 800\n",
               {"preds.csv:2:", "expected 7 comma-separated columns", "got 6"});
  expect_error("scene_id,im_id,obj_id,score,R,t\n", {"preds.csv:1:", "header"});
}

TEST(BopCsv, NonNumericFieldNamesLineAndField) {
  expect_error(std::string(kGood) + kGood + "48,x,1,0.9,1 0 0 0 1 0 0 0 1,10 20 800,0.08\n",
               {"preds.csv:3:", "im_id", "'x'"});
  expect_error(std::string(kGood) + "48,1,2,high,1 0 0 0 1 0 0 0 1,10 20 800,0.08\n",
               {"preds.csv:2:", "score"});
  expect_error(std::string(kGood) + "48,1,2,0.5,1 0 0 0 1 0 0 0,10 20 800,0.08\n",
               {"preds.csv:2:", "field R", "expected 9", "got 8"});
  expect_error(std::string(kGood) + "48,1,2,0.5,1 0 0 0 1 0 0 0 1,10 20 8o0,0.08\n",
               {"preds.csv:2:", "field t"});
  expect_error(std::string(kGood) + "48,1,2,nan,1 0 0 0 1 0 0 0 1,10 20 800,0.08\n",
               {"preds.csv:2:", "not a finite number"});
  expect_error(std::string(kGood) + "48,1.5,2,1,1 0 0 0 1 0 0 0 1,10 20 800,0.08\n",
               {"preds.csv:2:", "non-negative integer"});
}

TEST(BopCsv, NonOrthonormalRotationNamesLineAndTolerance) {
  expect_error(std::string(kGood) + "48,1,2,0.5,1 0 0 0 1.01 0 0 0 1,10 20 800,0.08\n",
               {"preds.csv:2:", "not a rotation", "tolerance 0.001"});
  // A reflection is orthonormal but not a rotation.
  expect_error(std::string(kGood) + "48,1,2,0.5,-1 0 0 0 1 0 0 0 1,10 20 800,0.08\n",
               {"preds.csv:2:", "det R = -1"});
  // Four printed digits pass.
  EXPECT_NO_THROW(parse_bop_csv("48,1,2,0.5,0.7071 -0.7071 0 0.7071 0.7071 0 0 0 1,0 0 800,1\n", "x"));
}

TEST(BopCsv, UnknownObjectIdNamesLine) {
  expect_error(std::string(kGood) + "48,1,22,0.5,1 0 0 0 1 0 0 0 1,10 20 800,0.08\n",
               {"preds.csv:2:", "unknown obj_id 22", "1..21"});
  expect_error("48,1,0,0.5,1 0 0 0 1 0 0 0 1,10 20 800,0.08\n", {"preds.csv:1:", "unknown obj_id 0"});
}

TEST(BopCsv, UnknownImageNamesLineAndSet) {
  BopReadOptions opt;
  opt.image_known = [](int scene, int im) { return scene == 48 && im == 1; };
  opt.image_set_name = "split 'keyframe'";
  expect_error(std::string(kGood) + "48,3,1,0.5,1 0 0 0 1 0 0 0 1,10 20 800,0.08\n",
               {"preds.csv:2:", "scene_id 48 im_id 3", "split 'keyframe'"}, opt);
}

TEST(BopCsv, InconsistentTimesNameBothLines) {
  expect_error(std::string(kGood) + "48,2,1,0.9,1 0 0 0 1 0 0 0 1,10 20 800,0.5\n" +
                   "48,1,3,0.9,1 0 0 0 1 0 0 0 1,10 20 800,0.0812\n",
               {"preds.csv:3:", "inconsistent time", "line 1", "tolerance 0.001"});
  // Within 1 ms is consistent (bop_toolkit's check), -1 is allowed, other negatives are not.
  EXPECT_NO_THROW(parse_bop_csv(std::string(kGood) + "48,1,3,0.9,1 0 0 0 1 0 0 0 1,10 20 800,0.0805\n", "x"));
  EXPECT_NO_THROW(parse_bop_csv("48,1,3,0.9,1 0 0 0 1 0 0 0 1,10 20 800,-1\n", "x"));
  expect_error("48,1,3,0.9,1 0 0 0 1 0 0 0 1,10 20 800,-2\n", {"preds.csv:1:", "negative"});
  expect_error(std::string(kGood) + "48,1,3,0.9,1 0 0 0 1 0 0 0 1,10 20 800,-1\n",
               {"preds.csv:2:", "inconsistent time"});
}

TEST(BopCsv, MissingFileIsNamed) {
  try {
    read_bop_csv("/nonexistent/preds.csv");
    FAIL();
  } catch (const kg::Error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/preds.csv"), std::string::npos) << e.what();
  }
}

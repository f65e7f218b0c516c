// Report formats: JSON shape and values, CSV rows, table labels, curve plot, overlays.
#include <gtest/gtest.h>

#include <set>

#include <cmath>
#include <fstream>

#include <opencv2/imgcodecs.hpp>

#include "data/atomic_file.h"
#include "data/image_io.h"
#include "eval/overlay.h"
#include "eval/report.h"
#include "tiny_root.h"

using namespace kg::eval;

namespace {
InstanceScore inst(int cls, double add, double adds) {
  InstanceScore s;
  s.class_id = cls;
  s.found = std::isfinite(add);
  s.add = add;
  s.adds = adds;
  return s;
}
const double kInf = std::numeric_limits<double>::infinity();
std::vector<InstanceScore> sample_scores() {
  return {inst(1, 0.01, 0.005), inst(1, 0.03, 0.01), inst(13, 0.2, 0.004), inst(20, kInf, kInf)};
}
}  // namespace

TEST(Report, JsonHasTheDocumentedShape) {
  const EvalSummary s = summarize(sample_scores());
  kg::eval::test::TempDir dir("report");
  write_json_report(dir.path / "report.json", s);
  const auto j = nlohmann::json::parse(kg::data::read_text_file(dir.path / "report.json"));
  ASSERT_TRUE(j["classes"].is_array());
  ASSERT_EQ(j["classes"].size(), 3u);
  const auto& c0 = j["classes"][0];
  EXPECT_EQ(c0["id"], 1);
  EXPECT_EQ(c0["name"], "002_master_chef_can");
  EXPECT_EQ(c0["instances"], 2);
  for (const char* k : {"add_auc", "adds_auc", "addsym_auc", "adds_2cm"}) {
    EXPECT_TRUE(c0.contains(k)) << k;
    EXPECT_TRUE(j["mean"].contains(k)) << k;
    EXPECT_TRUE(j["all"].contains(k)) << k;
  }
  EXPECT_EQ(j["mean"].size(), 4u);
  EXPECT_EQ(j["all"].size(), 4u);
  EXPECT_DOUBLE_EQ(j["all"]["adds_auc"].get<double>(), s.all.adds_auc);
  EXPECT_DOUBLE_EQ(j["mean"]["addsym_auc"].get<double>(), s.mean.addsym_auc);
  // Bowl: ADD 0.2 m fails, ADD-S 4 mm; one instance → VOCap step over [0, 0.1] is 100 (ADD(S) uses ADD-S).
  EXPECT_DOUBLE_EQ(j["classes"][1]["addsym_auc"].get<double>(), 100.0);
  EXPECT_DOUBLE_EQ(j["classes"][1]["add_auc"].get<double>(), 0.0);
  EXPECT_DOUBLE_EQ(j["all"]["adds_2cm"].get<double>(), 75.0);
  EXPECT_EQ(j["protocol"]["symmetric_set"], "ycb");
  EXPECT_EQ(j["protocol"]["missed"], 1);
  // No translation/rotation errors were given: the diagnostics are empty (null), not zero.
  EXPECT_EQ(j["errors"]["found"], 0);
  EXPECT_TRUE(j["errors"]["median_t_cm"].is_null());
  // The orientation diagnostics per class and for ALL; no network outputs, so no keypoint offsets.
  const char* orientation_keys[] = {"yaw_found",          "pred_yaw_spread_deg", "true_yaw_spread_deg",
                                    "median_yaw_err_deg", "rotation_found",      "median_r_full_deg",
                                    "median_r_shape_deg"};
  for (const char* k : orientation_keys) {
    EXPECT_TRUE(c0["orientation"].contains(k)) << k;
    EXPECT_TRUE(j["orientation"].contains(k)) << k;
  }
  EXPECT_EQ(c0["orientation"]["shape_symmetry"], "any turn about z");
  EXPECT_EQ(c0["orientation"]["shape_fixes_yaw"], false);
  EXPECT_TRUE(c0["orientation"]["median_r_shape_deg"].is_null());
  EXPECT_EQ(j["orientation"]["yaw_classes"], 0);
  EXPECT_TRUE(c0.contains("kp_offsets") && c0["kp_offsets"].is_null());
  EXPECT_TRUE(j.contains("kp_offsets") && j["kp_offsets"].is_null());
}

TEST(Report, KeypointOffsetsAndOrientationInJsonAndTable) {
  std::vector<InstanceScore> sc = sample_scores();
  sc[0].r_err_deg = 90;
  sc[0].r_err_shape_deg = 0;  // the can turned about its axis
  sc[0].yaw_true_deg = 10;
  sc[0].yaw_pred_deg = 100;
  EvalSummary s = summarize(sc);
  KeypointOffsetStats k;
  k.points = 2;
  k.sum_cm = {2.0, 4.0};
  add_keypoint_offsets(s, {{1, k}});
  const auto j = report_json(s);
  const auto& kp = j["classes"][0]["kp_offsets"];
  EXPECT_EQ(kp["points"], 2);
  EXPECT_DOUBLE_EQ(kp["mean_cm"].get<double>(), 1.5);
  EXPECT_EQ(kp["per_keypoint_cm"], nlohmann::json::array({1.0, 2.0}));
  EXPECT_TRUE(j["classes"][1]["kp_offsets"].is_null());  // the bowl had no labelled point
  EXPECT_DOUBLE_EQ(j["kp_offsets"]["mean_cm"].get<double>(), 1.5);
  EXPECT_DOUBLE_EQ(j["classes"][0]["orientation"]["median_r_full_deg"].get<double>(), 90.0);
  EXPECT_DOUBLE_EQ(j["classes"][0]["orientation"]["median_r_shape_deg"].get<double>(), 0.0);
  EXPECT_DOUBLE_EQ(j["classes"][0]["orientation"]["median_yaw_err_deg"].get<double>(), 90.0);
  // The per-class diagnostics alone (the trainer's validation records) are the same objects.
  const auto d = class_diagnostics_json(s);
  ASSERT_EQ(d.size(), 3u);
  EXPECT_EQ(d[0]["id"], 1);
  EXPECT_EQ(d[0]["orientation"], j["classes"][0]["orientation"]);
  EXPECT_EQ(d[0]["kp_offsets"], kp);
  const std::string table = format_table(s);
  EXPECT_NE(table.find("orientation diagnostics"), std::string::npos) << table;
  const size_t row = table.find(" 002_master_chef_can", table.find("orientation diagnostics"));
  ASSERT_NE(row, std::string::npos) << table;
  const std::string line = table.substr(row, table.find('\n', row) - row);
  EXPECT_NE(line.find("90.0      0.0       1.50        -  any turn about z"), std::string::npos) << line;
}

// Three classes (0 background, 1, 2), six points by hand: truth 0 0 1 1 1 2, predicted 0 1 1 1 2 2.
SegmentationStats hand_segmentation() {
  SegmentationStats g;
  g.num_classes = 3;
  g.confusion.assign(9, 0);
  const int64_t truth[] = {0, 0, 1, 1, 1, 2}, pred[] = {0, 1, 1, 1, 2, 2};
  for (int i = 0; i < 6; ++i) g.add(truth[i], pred[i]);
  return g;
}

TEST(Segmentation, StatsOfAHandCountedConfusion) {
  const SegmentationStats g = hand_segmentation();
  EXPECT_EQ(g.points(), 6);
  EXPECT_DOUBLE_EQ(g.accuracy_pct(), 100.0 * 4 / 6);
  EXPECT_DOUBLE_EQ(g.iou_pct(0), 50.0);  // 1 of {truth 2, predicted 1}
  EXPECT_DOUBLE_EQ(g.iou_pct(1), 50.0);  // 2 of {truth 3, predicted 3} = 4 points
  EXPECT_DOUBLE_EQ(g.iou_pct(2), 50.0);  // 1 of {truth 1, predicted 2}
  EXPECT_DOUBLE_EQ(g.recall_pct(1), 100.0 * 2 / 3);
  EXPECT_DOUBLE_EQ(g.precision_pct(2), 50.0);
  EXPECT_DOUBLE_EQ(g.mean_iou_pct(), 50.0);  // classes 1 and 2, not the background
  SegmentationStats twice = g;
  twice.merge(g);
  EXPECT_EQ(twice.points(), 12);
  EXPECT_DOUBLE_EQ(twice.iou_pct(1), 50.0);
  SegmentationStats bad = g;
  EXPECT_THROW(bad.add(3, 0), kg::Error);
  SegmentationStats other;
  other.num_classes = 4;
  other.confusion.assign(16, 1);
  EXPECT_THROW(bad.merge(other), kg::Error);
  EXPECT_TRUE(std::isnan(SegmentationStats{}.accuracy_pct()));
}

TEST(Report, SegmentationInJsonAndTable) {
  EvalSummary s = summarize(sample_scores());  // classes 1 (can), 13 (bowl), ...
  SegmentationStats g;
  g.num_classes = 22;
  g.confusion.assign(22 * 22, 0);
  for (int i = 0; i < 3; ++i) g.add(1, 1);
  g.add(1, 0);  // class 1: 3 of 4 points right, IoU 75 %
  g.add(0, 0);
  add_segmentation(s, g);
  const auto j = report_json(s);
  ASSERT_TRUE(j["segmentation"].is_object()) << j.dump(1);
  EXPECT_EQ(j["segmentation"]["points"], 5);
  EXPECT_DOUBLE_EQ(j["segmentation"]["accuracy_pct"].get<double>(), 80.0);
  EXPECT_DOUBLE_EQ(j["segmentation"]["mean_iou_pct"].get<double>(), 75.0);
  EXPECT_DOUBLE_EQ(j["classes"][0]["segmentation"]["iou_pct"].get<double>(), 75.0);
  EXPECT_DOUBLE_EQ(j["classes"][0]["segmentation"]["recall_pct"].get<double>(), 75.0);
  EXPECT_DOUBLE_EQ(j["classes"][0]["segmentation"]["precision_pct"].get<double>(), 100.0);
  EXPECT_TRUE(j["classes"][1]["segmentation"].is_null());  // no point of the second class
  const std::string table = format_table(s);
  EXPECT_NE(table.find("segmentation of the 5 sampled points: 80.0 % labelled right, mean IoU of the object "
                       "classes 75.0 %, background IoU 50.0 %"),
            std::string::npos)
      << table;
  EXPECT_TRUE(j["pixel_segmentation"].is_null());  // no pixel head
  EXPECT_EQ(table.find("pixel head"), std::string::npos);
  // With a pixel head its confusion over the pixels has a line and a JSON object of its own.
  add_segmentation(s, g, hand_segmentation());
  const auto k = report_json(s);
  ASSERT_TRUE(k["pixel_segmentation"].is_object()) << k.dump(1);
  EXPECT_EQ(k["pixel_segmentation"]["points"], 6);
  EXPECT_DOUBLE_EQ(k["pixel_segmentation"]["mean_iou_pct"].get<double>(), 50.0);
  EXPECT_NE(format_table(s).find("pixel head's segmentation of all 6 pixels: 66.7 % labelled right"),
            std::string::npos)
      << format_table(s);
  // Without a network evaluation there is none.
  EXPECT_TRUE(report_json(summarize(sample_scores()))["segmentation"].is_null());
}

TEST(Report, TableAndJsonCarryThePoseErrorDiagnostics) {
  std::vector<InstanceScore> sc = sample_scores();
  const double t[] = {0.01, 0.02, 0.04};
  const double r[] = {4.0, 8.0, 30.0};  // the third is the bowl (symmetric): not in the rotation median
  for (int i = 0; i < 3; ++i) {
    sc[i].t_err = t[i];
    sc[i].r_err_deg = r[i];
  }
  const EvalSummary s = summarize(sc);
  const std::string table = format_table(s);
  EXPECT_NE(
      table.find("pose errors of the 3 found instances: translation median 2.00 cm, 90% 3.60 cm; rotation "
                 "(2 asymmetric) median 6.0 deg, 90% 7.6 deg"),
      std::string::npos)
      << table;
  const auto j = report_json(s);
  EXPECT_DOUBLE_EQ(j["errors"]["median_t_cm"].get<double>(), 2.0);
  EXPECT_EQ(j["errors"]["asymmetric_found"], 2);
  EXPECT_DOUBLE_EQ(j["errors"]["median_r_deg"].get<double>(), 6.0);
  // Per class: the can's two instances (1 and 2 cm, 4 and 8 deg), the bowl's translation but no rotation
  // (symmetric), the missed clamp nothing.
  EXPECT_DOUBLE_EQ(j["classes"][0]["errors"]["median_t_cm"].get<double>(), 1.5);
  EXPECT_DOUBLE_EQ(j["classes"][0]["errors"]["median_r_deg"].get<double>(), 6.0);
  EXPECT_DOUBLE_EQ(j["classes"][1]["errors"]["median_t_cm"].get<double>(), 4.0);
  EXPECT_TRUE(j["classes"][1]["errors"]["median_r_deg"].is_null());
  EXPECT_EQ(j["classes"][2]["errors"]["found"], 0);
  EXPECT_TRUE(j["classes"][2]["errors"]["median_t_cm"].is_null());
  auto row_of = [&](const std::string& name) {
    const size_t at = table.find(name);
    return at == std::string::npos ? std::string() : table.substr(at, table.find('\n', at) - at);
  };
  EXPECT_NE(row_of(" 002_master_chef_can").find("1.50     6.0"), std::string::npos) << table;
  EXPECT_NE(row_of("*024_bowl").find("4.00       -"), std::string::npos) << table;
  EXPECT_NE(row_of("*052_extra_large_clamp").find("     -       -"), std::string::npos) << table;
  EXPECT_NE(row_of("ALL instances pooled").find("2.00     6.0"), std::string::npos) << table;
}

TEST(Report, CsvHasClassMeanAndAllRows) {
  const EvalSummary s = summarize(sample_scores());
  const std::string csv = format_report_csv(s);
  std::vector<std::string> lines;
  std::istringstream in(csv);
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  ASSERT_EQ(lines.size(), 1u + 3u + 2u);
  EXPECT_EQ(lines[0], "row,id,name,instances,add_auc,adds_auc,addsym_auc,adds_2cm");
  EXPECT_EQ(lines[1].rfind("class,1,002_master_chef_can,2,", 0), 0u) << lines[1];
  EXPECT_EQ(lines[4].rfind("mean,,mean of classes,4,", 0), 0u) << lines[4];
  EXPECT_EQ(lines[5].rfind("all,,all instances pooled,4,", 0), 0u) << lines[5];
}

TEST(Report, TableLabelsMeanAndAllRowsAndMarksSymmetric) {
  const EvalSummary s = summarize(sample_scores());
  const std::string t = format_table(s);
  EXPECT_NE(t.find("ADD-S<2cm"), std::string::npos);
  EXPECT_NE(t.find("*024_bowl"), std::string::npos);
  EXPECT_NE(t.find(" 002_master_chef_can"), std::string::npos);
  EXPECT_NE(t.find("MEAN of 3 classes"), std::string::npos);
  EXPECT_NE(t.find("ALL instances pooled"), std::string::npos);
  EXPECT_NE(t.find("missed objects (no prediction): 1 of 4"), std::string::npos);
  char all_row[64];
  std::snprintf(all_row, sizeof(all_row), "%7.2f  %7.2f", s.all.adds_auc, s.all.addsym_auc);
  EXPECT_NE(t.find(all_row), std::string::npos) << t;
}

TEST(Report, CurvesPngIsWrittenWithBothCurves) {
  kg::eval::test::TempDir dir("curves");
  const auto path = dir.path / "curves.png";
  write_curves_png(path, sample_scores(), SymmetricSet::ycb);
  const cv::Mat img = kg::data::read_color_png(path);
  EXPECT_EQ(img.cols, 800);
  EXPECT_EQ(img.rows, 560);
  int blue = 0, red = 0;
  for (int v = 0; v < img.rows; ++v)
    for (int u = 0; u < img.cols; ++u) {
      const auto p = img.at<cv::Vec3b>(v, u);
      blue += p == cv::Vec3b(31, 119, 180);
      red += p == cv::Vec3b(214, 39, 40);
    }
  EXPECT_GT(blue, 500);
  EXPECT_GT(red, 500);
}

TEST(Report, ClassCurvesAreOnePanelPerClassInOneFigure) {
  const std::vector<InstanceScore> scores = sample_scores();
  std::set<int> classes;
  for (const InstanceScore& s : scores) classes.insert(s.class_id);
  ASSERT_EQ(classes.size(), 3u);
  const cv::Mat img = render_class_curves(scores, SymmetricSet::ycb, 2);
  EXPECT_EQ(img.cols, 800);  // 2 panels a row, 400 wide
  EXPECT_EQ(img.rows, 600);  // 2 rows of 300
  // Each panel draws its own legend and ADD-S curve (blue; where ADD(S) equals it, red covers it, leaving
  // the legend's stroke): the can's two curves differ, the bowl's and the missed clamp's coincide. The fourth
  // cell is empty (white).
  auto blue_in = [&](int col, int row) {
    const cv::Mat panel = img(cv::Rect(col * 400, row * 300, 400, 300));
    int n = 0;
    for (int v = 0; v < panel.rows; ++v)
      for (int u = 0; u < panel.cols; ++u) n += panel.at<cv::Vec3b>(v, u) == cv::Vec3b(31, 119, 180);
    return n;
  };
  EXPECT_GT(blue_in(0, 0), 300);
  EXPECT_GT(blue_in(1, 0), 50);
  EXPECT_GT(blue_in(0, 1), 50);
  EXPECT_EQ(blue_in(1, 1), 0);
  EXPECT_NE(kg::test::error_message([] { render_class_curves({}, SymmetricSet::ycb); }).find("no instance"),
            std::string::npos);
}

TEST(Report, AccuracyAtIsInclusiveStep) {
  const std::vector<double> d = {0.01, 0.02, 0.05, kInf};
  EXPECT_DOUBLE_EQ(accuracy_at(d, 0.0), 0.0);
  EXPECT_DOUBLE_EQ(accuracy_at(d, 0.02), 50.0);
  EXPECT_DOUBLE_EQ(accuracy_at(d, 0.1), 75.0);
}

TEST(Overlay, ProjectsModelPointsInClassColour) {
  const cv::Mat rgb(480, 640, CV_8UC3, cv::Scalar(0, 0, 0));
  ModelSet models;
  ModelCloud one(1, 3);
  one << 0.0, 0.0, 0.0;
  models.emplace(4, ModelPoints(one));
  Eigen::Matrix3d K;
  K << 1000, 0, 320, 0, 1000, 240, 0, 0, 1;
  PosePrediction p;
  p.class_id = 4;                               // colour without a zero channel
  p.pose.t = Eigen::Vector3d(0.1, -0.05, 1.0);  // → u = 420, v = 190
  PosePrediction behind = p;
  behind.pose.t.z() = -1.0;
  const cv::Mat out = draw_pose_overlay(rgb, K, {p, behind}, models);
  const auto c = class_colour(4);
  EXPECT_EQ(out.at<cv::Vec3b>(190, 420), cv::Vec3b(c[0], c[1], c[2]));
  EXPECT_EQ(cv::countNonZero(out.reshape(1)), 3);  // one pixel, three channels; the point behind is skipped
  EXPECT_EQ(cv::countNonZero(rgb.reshape(1)), 0);  // input untouched
}

// kgpose_data inspect: JSON facts and the overlay PNG on a tiny frame.
#include <cstdio>
#include <memory>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "data/image_io.h"
#include "tiny_dataset.h"

namespace kg::data {
namespace {

std::string run(const std::string& cmd, int* status) {
  std::string out;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) return out;
  char buf[4096];
  while (size_t n = std::fread(buf, 1, sizeof buf, p)) out.append(buf, n);
  *status = ::pclose(p);
  return out;
}

TEST(InspectCommand, PrintsJsonFactsAndWritesOverlay) {
  const auto root = testing::make_tiny_root("inspect", 1, 0);
  const auto png = root / "overlay.png";
  int st = -1;
  const std::string out = run(std::string(KG_BIN_DIR) + "/kgpose_data inspect " + root.string() +
                                  " 0001/000001 --json --points 1024 --png " + png.string(),
                              &st);
  ASSERT_EQ(st, 0) << out;
  const auto j = nlohmann::json::parse(out);
  EXPECT_EQ(j["frame"], "data/0001/000001");
  EXPECT_EQ(j["factor_depth"], 10000.0);
  EXPECT_EQ(j["K"][0][0], 60.0);
  EXPECT_EQ(j["valid_depth_pixels"], 64 * 48 - 4);
  EXPECT_EQ(j["sampled_points"], 1024);
  ASSERT_EQ(j["objects"].size(), 2u);
  EXPECT_EQ(j["objects"][0]["cls"], 2);
  EXPECT_EQ(j["objects"][0]["name"], "003_cracker_box");
  EXPECT_NEAR(j["objects"][0]["t"][2].get<double>(), 0.7, 1e-12);
  EXPECT_GE(j["objects"][0]["model_points_on_label"].get<double>(),
            0.95 * j["objects"][0]["model_points_in_image"].get<double>());
  const double median = j["median_depth_m"].get<double>();
  EXPECT_GT(median, 0.2);
  EXPECT_LT(median, 3.0);
  EXPECT_TRUE(j["warnings"].empty()) << j["warnings"].dump();
  const cv::Mat o = read_color_png(png, {64, 48});
  const cv::Mat src = read_color_png(frame_paths(root, {1, 1}).color);
  EXPECT_GT(cv::norm(o, src, cv::NORM_L1), 0);  // something was drawn
  // Model points in millimetres (a common unit mistake) are flagged.
  Points3 pts = read_xyz_file(root / "models" / "003_cracker_box" / "points.xyz");
  write_xyz_file(root / "models" / "003_cracker_box" / "points.xyz", pts * 1000.0);
  const auto j2 = nlohmann::json::parse(run(
      std::string(KG_BIN_DIR) + "/kgpose_data inspect " + root.string() + " 0001/000001 --json --points 1024",
      &st));
  ASSERT_EQ(j2["warnings"].size(), 1u) << j2.dump();
  EXPECT_NE(j2["warnings"][0].get<std::string>().find("003_cracker_box"), std::string::npos);
  // Depth written 10x too small for its factor_depth (centimetres for YCB's 0.1 mm, say): the median depth
  // says so.
  const auto depth_path = frame_paths(root, {1, 1}).depth;
  const cv::Mat d = read_depth_png(depth_path);
  cv::Mat small;
  d.convertTo(small, CV_16UC1, 0.1);
  write_depth_png(depth_path, small);
  const auto j3 = nlohmann::json::parse(run(
      std::string(KG_BIN_DIR) + "/kgpose_data inspect " + root.string() + " 0001/000001 --json --points 1024",
      &st));
  ASSERT_EQ(st, 0);
  EXPECT_NEAR(j3["median_depth_m"].get<double>(), median / 10, 1e-3);
  bool named = false;
  for (const auto& w : j3["warnings"])
    named = named || w.get<std::string>().find("depth scale is wrong") != std::string::npos;
  EXPECT_TRUE(named) << j3["warnings"].dump();
  // A bad frame id gives an error naming it and a non-zero status.
  const std::string err =
      run(std::string(KG_BIN_DIR) + "/kgpose_data inspect " + root.string() + " 0001/000009 2>&1", &st);
  EXPECT_NE(st, 0);
  EXPECT_NE(err.find("000009-color.png"), std::string::npos) << err;
}

}  // namespace
}  // namespace kg::data

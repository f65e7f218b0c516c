// BOP's annotation files read from hand-written examples in the documented layout: units converted to metres,
// symmetries, per-image cameras, and errors naming the file and the entry.
#include <gtest/gtest.h>

#include <fstream>
#include <string>

#include "core/check.h"
#include "data/bop_format.h"
#include "test_util.h"

using namespace kg::data;

namespace {

std::filesystem::path write(const kg::test::TempDir& dir, const std::string& name, const std::string& text) {
  const std::filesystem::path p = dir.path / name;
  std::ofstream(p) << text;
  return p;
}

}  // namespace

TEST(BopFormat, ModelsInfoInMetresWithSymmetries) {
  kg::test::TempDir dir("bop_models_info");
  const auto p = write(dir, "models_info.json", R"({
    "1": {"diameter": 172.06, "min_x": -51.2, "min_y": -51.0, "min_z": -70.3, "size_x": 102.4, "size_y": 102.0,
          "size_z": 140.6, "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]},
    "13": {"diameter": 161.3, "min_x": -80, "min_y": -80, "min_z": -26, "size_x": 160, "size_y": 160, "size_z": 52,
           "symmetries_discrete": [[-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 12.5, 0, 0, 0, 1]]},
    "5": {"diameter": 100, "min_x": 0, "min_y": 0, "min_z": 0, "size_x": 1, "size_y": 2, "size_z": 3}
  })");
  const auto info = read_bop_models_info(p);
  ASSERT_EQ(info.size(), 3u);
  EXPECT_DOUBLE_EQ(info.at(1).diameter, 0.17206);
  EXPECT_DOUBLE_EQ(info.at(1).min.z(), -0.0703);
  EXPECT_DOUBLE_EQ(info.at(1).size.x(), 0.1024);
  ASSERT_EQ(info.at(1).symmetries_continuous.size(), 1u);
  EXPECT_EQ(info.at(1).symmetries_continuous[0].axis, Eigen::Vector3d(0, 0, 1));
  ASSERT_EQ(info.at(13).symmetries_discrete.size(), 1u);
  EXPECT_DOUBLE_EQ(info.at(13).symmetries_discrete[0](0, 0), -1.0);
  EXPECT_DOUBLE_EQ(info.at(13).symmetries_discrete[0](2, 3), 0.0125) << "the offset in metres";
  EXPECT_TRUE(info.at(5).symmetries_discrete.empty() && info.at(5).symmetries_continuous.empty());

  const auto bad = [&](const std::string& text) {
    return kg::test::error_message([&] { read_bop_models_info(write(dir, "bad.json", text)); });
  };
  EXPECT_NE(bad(R"({"x": {"diameter": 1}})").find("'x' is not an integer id"), std::string::npos);
  EXPECT_NE(
      bad(R"({"2": {"diameter": 0, "min_x": 0, "min_y": 0, "min_z": 0, "size_x": 1, "size_y": 1, "size_z": 1}})")
          .find("diameter must be > 0"),
      std::string::npos);
  EXPECT_NE(bad(R"({"2": {"diameter": 10, "min_x": 0, "size_x": 1}})").find("'min_y'"), std::string::npos);
  EXPECT_NE(
      bad(R"({"2": {"diameter": 10, "min_x": 0, "min_y": 0, "min_z": 0, "size_x": 1, "size_y": 1, "size_z": 1,
                   "symmetries_discrete": [[2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]}})")
          .find("not a rotation matrix"),
      std::string::npos);
  EXPECT_NE(bad("{not json").find("not valid JSON"), std::string::npos);
  EXPECT_NE(
      kg::test::error_message([&] { read_bop_models_info(dir.path / "missing.json"); }).find("missing.json"),
      std::string::npos);
}

TEST(BopFormat, SceneGtCameraInfoAndTargets) {
  kg::test::TempDir dir("bop_scene");
  const auto gt = read_bop_scene_gt(write(dir, "scene_gt.json", R"({
    "0": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [10.5, -20, 800], "obj_id": 2},
          {"cam_R_m2c": [0, -1, 0, 1, 0, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 650], "obj_id": 13}],
    "7": []
  })"));
  ASSERT_EQ(gt.size(), 2u);
  ASSERT_EQ(gt.at(0).size(), 2u);
  EXPECT_EQ(gt.at(0)[1].obj_id, 13);
  EXPECT_TRUE(gt.at(0)[0].t.isApprox(Eigen::Vector3d(0.0105, -0.02, 0.8)));
  EXPECT_DOUBLE_EQ(gt.at(0)[1].R(0, 1), -1.0);
  EXPECT_TRUE(gt.at(7).empty());

  const auto cam = read_bop_scene_camera(write(dir, "scene_camera.json", R"({
    "0": {"cam_K": [1066.778, 0, 312.9869, 0, 1067.487, 241.3109, 0, 0, 1], "depth_scale": 0.1}
  })"));
  EXPECT_DOUBLE_EQ(cam.at(0).K(0, 0), 1066.778);
  EXPECT_DOUBLE_EQ(cam.at(0).K(1, 2), 241.3109);
  EXPECT_DOUBLE_EQ(cam.at(0).depth_scale_mm, 0.1);

  const auto info = read_bop_scene_gt_info(write(dir, "scene_gt_info.json", R"({
    "0": [{"bbox_obj": [10, 20, 30, 40], "bbox_visib": [12, 20, 28, 40], "px_count_all": 1200,
           "px_count_valid": 1100, "px_count_visib": 1000, "visib_fract": 0.8333}]
  })"));
  EXPECT_EQ(info.at(0)[0].bbox_visib[0], 12);
  EXPECT_EQ(info.at(0)[0].px_count_visib, 1000);
  EXPECT_DOUBLE_EQ(info.at(0)[0].visib_fract, 0.8333);

  const auto targets = read_bop_targets(write(
      dir, "test_targets_bop19.json", R"([{"im_id": 1, "inst_count": 1, "obj_id": 2, "scene_id": 48}])"));
  ASSERT_EQ(targets.size(), 1u);
  EXPECT_EQ(targets[0].scene_id, 48);
  EXPECT_EQ(targets[0].inst_count, 1);

  EXPECT_NE(
      kg::test::error_message([&] {
        read_bop_scene_gt(write(dir, "g.json", R"({"3": [{"cam_R_m2c": [1, 0, 0], "cam_t_m2c": [0, 0, 1],
                                                                "obj_id": 1}]})"));
      }).find("image 3, instance 0: expected 'cam_R_m2c' as 9 numbers"),
      std::string::npos);
  EXPECT_NE(kg::test::error_message([&] {
              read_bop_scene_camera(write(
                  dir, "c.json", R"({"0": {"cam_K": [1, 0, 0, 0, 1, 0, 0, 0, 1], "depth_scale": -1}})"));
            }).find("depth_scale must be > 0"),
            std::string::npos);
  EXPECT_NE(kg::test::error_message([&] {
              read_bop_targets(
                  write(dir, "t.json", R"([{"im_id": 1, "inst_count": 0, "obj_id": 2, "scene_id": 48}])"));
            }).find("inst_count >= 1"),
            std::string::npos);
}

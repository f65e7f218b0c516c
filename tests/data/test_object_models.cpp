// Model / keypoint / corner / mesh files, split lists and box files.
#include <fstream>

#include <gtest/gtest.h>

#include "core/check.h"
#include "data/object_models.h"
#include "data/ycb_split.h"
#include "tiny_dataset.h"

#include "test_util.h"

namespace kg::data {
namespace {

namespace fs = std::filesystem;
using testing::fresh_dir;

using kg::test::error_message;

TEST(ObjectModels, LoadsPointsKeypointsCornersAndCentre) {
  const auto root = fresh_dir("models");
  testing::write_plate_model(root, 4, 0.05);
  const ObjectModel m = load_object_model({root, {}}, 4);
  EXPECT_EQ(m.name, "005_tomato_soup_can");
  EXPECT_EQ(m.points.rows(), 121);
  EXPECT_EQ(m.keypoints.rows(), 8);
  EXPECT_NEAR(m.points(120, 0), 0.045, 1e-9);
  // Centre = mean of the 8 corners; make it non-trivial by shifting the corners.
  Points3 c = m.corners;
  c.col(0).array() += 0.3;
  write_xyz_file(root / "keypoints" / "005_tomato_soup_can_corners.txt", c);
  const ObjectModel m2 = load_object_model({root, {}}, 4);
  EXPECT_NEAR(m2.center.x(), 0.3, 1e-9);
  EXPECT_NEAR(m2.center.y(), 0.0, 1e-9);
  EXPECT_NEAR(model_diameter(m.points), std::sqrt(2.0) * 0.09, 1e-9);
  // A configurable keypoint folder.
  fs::rename(root / "keypoints", root / "kp2");
  EXPECT_NO_THROW(load_object_model({root, root / "kp2"}, 4));
}

TEST(ObjectModelsBadInput, MissingAndMalformedFiles) {
  const auto root = fresh_dir("models");
  testing::write_plate_model(root, 4, 0.05);
  std::string e = error_message([&] { load_object_model({root, {}}, 7); });
  EXPECT_NE(e.find("missing point file"), std::string::npos) << e;
  EXPECT_NE(e.find("008_pudding_box/points.xyz"), std::string::npos) << e;
  e = error_message([&] { load_object_model({root, {}}, 0); });
  EXPECT_NE(e.find("class id 0 out of range"), std::string::npos) << e;
  fs::remove(root / "keypoints" / "005_tomato_soup_can_8_kps.txt");
  e = error_message([&] { load_object_model({root, {}}, 4); });
  EXPECT_NE(e.find("005_tomato_soup_can_8_kps.txt"), std::string::npos) << e;
  { std::ofstream(root / "keypoints" / "005_tomato_soup_can_8_kps.txt") << "0 0 0\n1 1 1\n"; }
  e = error_message([&] { load_object_model({root, {}}, 4); });
  EXPECT_NE(e.find("holds 2 points, expected 8"), std::string::npos) << e;
  { std::ofstream(root / "bad.xyz") << "0 0 0\n1 x 1\n"; }
  e = error_message([&] { read_xyz_file(root / "bad.xyz"); });
  EXPECT_NE(e.find("bad.xyz:2: expected 3 numbers"), std::string::npos) << e;
}

TEST(ObjectModels, ReadsObjMeshWithTexture) {
  const auto dir = fresh_dir("mesh");
  {
    std::ofstream(dir / "m.mtl") << "newmtl mat\nmap_Kd texture_map.png\n";
    std::ofstream(dir / "m.obj")
        << "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
           "usemtl mat\nf 1/1 2/2 3/3 4/4\n";
  }
  const TriMesh m = read_mesh(dir / "m.obj");
  EXPECT_EQ(m.faces.rows(), 2);  // the quad is triangulated
  EXPECT_GE(m.vertices.rows(), 4);
  EXPECT_EQ(m.uv.rows(), m.vertices.rows());
  EXPECT_EQ(m.texture.filename(), "texture_map.png");
  EXPECT_NEAR(m.vertices.col(0).maxCoeff(), 1.0, 1e-9);
  const std::string e = error_message([&] { read_mesh(dir / "none.obj"); });
  EXPECT_NE(e.find("missing mesh file"), std::string::npos) << e;
}

TEST(YcbSplit, ParsesAllIdForms) {
  FrameId a = parse_frame_id("0048/000001");
  EXPECT_EQ(a.sequence, 48);
  EXPECT_EQ(a.frame, 1);
  EXPECT_EQ(a.rel(), "data/0048/000001");
  EXPECT_EQ(parse_frame_id("data/0048/000001\r"), a);
  const FrameId s = parse_frame_id("data_syn/012345");
  EXPECT_TRUE(s.synthetic());
  EXPECT_EQ(s.frame, 12345);
  EXPECT_EQ(s.rel(), "data_syn/012345");
  EXPECT_EQ(frame_paths("/r", a).meta, fs::path("/r/data/0048/000001-meta.mat"));
  EXPECT_EQ(frame_paths("/r", s).color, fs::path("/r/data_syn/012345-color.png"));
}

TEST(YcbSplit, ReadsListsAndResolvesNames) {
  const auto root = fresh_dir("split");
  fs::create_directories(root / "image_sets");
  {
    std::ofstream(root / "image_sets" / "keyframe.txt") << "0048/000001\n0059/000010\n\n";
    std::ofstream(root / "train_data_list.txt")
        << "data/0000/000001\ndata_syn/000000";  // no trailing newline
  }
  EXPECT_EQ(read_split_list(resolve_split(root, "keyframe")).size(), 2u);
  EXPECT_EQ(resolve_split(root, "test"), root / "image_sets" / "keyframe.txt");
  // A list of the user's own by name, and the same by path.
  std::ofstream(root / "image_sets" / "few.txt") << "0048/000001\n";
  EXPECT_EQ(resolve_split(root, "few"), root / "image_sets" / "few.txt");
  EXPECT_EQ(resolve_split(root, "image_sets/few.txt"), root / "image_sets" / "few.txt");
  const auto train = read_split_list(resolve_split(root, "train"));
  ASSERT_EQ(train.size(), 2u);
  EXPECT_TRUE(train[1].synthetic());
  write_split_list(root / "out.txt", train, true);
  EXPECT_EQ(read_split_list(root / "out.txt"), train);
  std::string e = error_message([&] { resolve_split(root, "val"); });
  EXPECT_NE(e.find("split \"val\" not found"), std::string::npos) << e;
  { std::ofstream(root / "bad.txt") << "0048/000001\n48-1\n"; }
  e = error_message([&] { read_split_list(root / "bad.txt"); });
  EXPECT_NE(e.find("bad.txt:2"), std::string::npos) << e;
  EXPECT_NE(e.find("\"48-1\""), std::string::npos) << e;
}

TEST(YcbSplit, BoxFileRoundTripAndErrors) {
  const auto dir = fresh_dir("box");
  write_box_file(dir / "b-box.txt", {{2, 1.5, 2.5, 30, 40}, {21, 0, 0, 5, 5}});
  const auto b = read_box_file(dir / "b-box.txt");
  ASSERT_EQ(b.size(), 2u);
  EXPECT_EQ(b[1].cls, 21);
  EXPECT_DOUBLE_EQ(b[0].x1, 1.5);
  { std::ofstream(dir / "x-box.txt") << "999_nothing 1 2 3 4\n"; }
  const std::string e = error_message([&] { read_box_file(dir / "x-box.txt"); });
  EXPECT_NE(e.find("unknown class name \"999_nothing\""), std::string::npos) << e;
}

}  // namespace
}  // namespace kg::data

// Generated datasets read back with kg_data's readers: meta.mat, projections vs label masks, depth vs the
// re-rendered model surface, boxes, splits and classes.txt, byte-identical repeats and user meshes.
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <set>
#include <sstream>

#include <opencv2/core.hpp>

#include "data/image_io.h"
#include "data/object_models.h"
#include "data/synth/mesh_io.h"
#include "data/synth/rasterizer.h"
#include "data/synth/ycb_objects.h"
#include "data/ycb_classes.h"
#include "data/ycb_meta.h"
#include "data/ycb_split.h"
#include "data/ycb_video.h"
#include "synth_test_util.h"

namespace {

namespace fs = std::filesystem;
using namespace kg::data;
using namespace kg::data::synth;
using kg::synth_test::small_dataset;

std::vector<FrameId> all_frames() {
  std::vector<FrameId> ids;
  for (int s = 0; s < 3; ++s)
    for (int f = 1; f <= 2; ++f) ids.push_back(FrameId{s, f});
  return ids;
}

TEST(SynthDataset, MetaLoadsWithReaderAndMatchesLayout) {
  const fs::path root = small_dataset();
  const Eigen::Matrix3d K = default_intrinsics(160, 120);
  for (const FrameId& id : all_frames()) {
    const FramePaths p = frame_paths(root, id);
    const YcbMeta meta = read_ycb_meta(p.meta);
    ASSERT_EQ(meta.cls_indexes.size(), 4u) << p.meta;
    ASSERT_EQ(meta.poses.size(), 4u);
    EXPECT_TRUE(meta.has_intrinsic);
    EXPECT_NEAR((meta.K - K).norm(), 0.0, 1e-9);
    EXPECT_NEAR(K(0, 0), 1066.778 / 4, 1e-9);  // K1 scaled 640 -> 160
    EXPECT_EQ(meta.factor_depth, 10000.0);
    ASSERT_EQ(meta.center.rows(), 4);
    ASSERT_TRUE(meta.rotation_translation_matrix.has_value());
    std::set<int> distinct(meta.cls_indexes.begin(), meta.cls_indexes.end());
    EXPECT_EQ(distinct.size(), 4u) << "a class appears twice in one frame";
    for (size_t i = 0; i < meta.poses.size(); ++i) {
      const Eigen::Matrix3d R = meta.poses[i].leftCols<3>();
      EXPECT_NEAR((R * R.transpose() - Eigen::Matrix3d::Identity()).norm(), 0, 1e-9);
      EXPECT_NEAR(R.determinant(), 1.0, 1e-9);
      const Eigen::Vector3d t = meta.poses[i].col(3);
      EXPECT_GT(t.z(), 0.4);  // camera 0.6-1.3 m from the target; objects are in front of it
      EXPECT_LT(t.z(), 1.6);
      EXPECT_NEAR(meta.center(i, 0), K(0, 0) * t.x() / t.z() + K(0, 2), 1e-6);
    }
    const std::vector<Box2d> boxes = read_box_file(p.box);
    ASSERT_EQ(boxes.size(), meta.cls_indexes.size());
    for (size_t i = 0; i < boxes.size(); ++i) {
      EXPECT_EQ(boxes[i].cls, meta.cls_indexes[i]);
      EXPECT_LE(boxes[i].x1, boxes[i].x2);
      EXPECT_LE(boxes[i].y1, boxes[i].y2);
    }
    // Label ids are background or one of the frame's classes.
    const cv::Mat label = read_label_png(p.label, {160, 120});
    for (int k = 0; k < label.rows * label.cols; ++k)
      ASSERT_TRUE(label.data[k] == 0 || distinct.count(label.data[k])) << "label " << int(label.data[k]);
  }
}

TEST(SynthDataset, ProjectedModelPointsLandInLabelMask) {
  const fs::path root = small_dataset();
  const ModelPaths mp{root, {}};
  long visible = 0, inside = 0;
  for (const FrameId& id : all_frames()) {
    const FramePaths p = frame_paths(root, id);
    const YcbMeta meta = read_ycb_meta(p.meta);
    const cv::Mat depth = read_depth_png(p.depth, {160, 120});
    const cv::Mat label = read_label_png(p.label, {160, 120});
    for (size_t i = 0; i < meta.cls_indexes.size(); ++i) {
      const Points3 pts = read_xyz_file(mp.points(meta.cls_indexes[i]));
      EXPECT_GT(pts.rows(), 2500);
      for (Eigen::Index k = 0; k < pts.rows(); ++k) {
        const Eigen::Vector3d pc =
            meta.poses[i].leftCols<3>() * pts.row(k).transpose() + meta.poses[i].col(3);
        const int u = static_cast<int>(std::lround(meta.K(0, 0) * pc.x() / pc.z() + meta.K(0, 2)));
        const int v = static_cast<int>(std::lround(meta.K(1, 1) * pc.y() / pc.z() + meta.K(1, 2)));
        if (u < 0 || v < 0 || u >= 160 || v >= 120) continue;
        const double d = depth.at<uint16_t>(v, u) / meta.factor_depth;
        // Visible: the stored depth at the pixel is this point's depth (not an occluder in front of it).
        if (d <= 0 || std::abs(d - pc.z()) > 0.01) continue;
        ++visible;
        inside += label.at<uint8_t>(v, u) == meta.cls_indexes[i];
      }
    }
  }
  ASSERT_GT(visible, 2000);
  EXPECT_GE(static_cast<double>(inside) / visible, 0.95) << inside << " of " << visible;
}

TEST(SynthDataset, DepthAgreesWithReRenderedModelsWithinSensorNoise) {
  const fs::path root = small_dataset();
  const ModelPaths mp{root, {}};
  const DepthSensorModel sensor;  // the model the generator used
  std::map<int, TexturedMesh> meshes;
  long checked = 0, holes = 0, noisy = 0, label_ok = 0, labelled = 0;
  double max_excess = -1;
  for (const FrameId& id : all_frames()) {
    const FramePaths p = frame_paths(root, id);
    const YcbMeta meta = read_ycb_meta(p.meta);
    std::vector<DrawItem> items;
    for (size_t i = 0; i < meta.cls_indexes.size(); ++i) {
      const int c = meta.cls_indexes[i];
      if (!meshes.count(c)) meshes[c] = load_user_mesh(mp.mesh(c), 1.0, 0);  // the written textured.obj
      Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
      T.matrix().topRows<3>() = meta.poses[i];
      items.push_back({&meshes[c], T.cast<float>(), static_cast<int>(i)});
    }
    GBuffer gb;
    rasterize(PinholeCamera::from_K(meta.K, 160, 120), items, gb);
    const cv::Mat depth = read_depth_png(p.depth, {160, 120});
    const cv::Mat label = read_label_png(p.label, {160, 120});
    for (int k = 0; k < 160 * 120; ++k) {
      const int lab = label.data[k];
      if (lab == 0) continue;
      ++labelled;
      label_ok += gb.item[k] >= 0 && meta.cls_indexes[gb.item[k]] == lab;
      if (gb.item[k] < 0 || meta.cls_indexes[gb.item[k]] != lab) continue;
      const uint16_t raw = reinterpret_cast<const uint16_t*>(depth.data)[k];
      if (raw == 0) {
        ++holes;
        continue;
      }
      const double z = gb.depth[k], d = raw / meta.factor_depth;
      ++checked;
      noisy += std::abs(d - z) > 1.0 / meta.factor_depth;
      // 1e-5 m slack for the 7-digit OBJ coordinates.
      max_excess = std::max(max_excess, std::abs(d - z) - sensor.max_error(z) - 1e-5);
    }
  }
  ASSERT_GT(checked, 3000);
  EXPECT_LE(max_excess, 0.0) << "depth further from the surface than the injected noise allows";
  EXPECT_GE(static_cast<double>(label_ok) / labelled, 0.99);
  EXPECT_GT(holes, 0) << "no sensor holes at object pixels";
  EXPECT_GT(static_cast<double>(noisy) / checked, 0.5) << "depth is not noisy like a sensor";
}

TEST(SynthDataset, ValSequencesAreTheirOwnSplit) {
  // 3 sequences, 1 frame each: sequence 0 trains, 1 validates, 2 is the held-out test sequence.
  auto o = kg::synth_test::small_options(kg::synth_test::fresh_dir("val_split"));
  o.frames = 1;
  o.val_sequences = 1;
  generate_dataset(o);
  const auto train = read_split_list(o.out / "image_sets" / "train.txt");
  const auto val = read_split_list(o.out / "image_sets" / "val.txt");
  const auto key = read_split_list(o.out / "image_sets" / "keyframe.txt");
  ASSERT_EQ(train.size(), 1u);
  ASSERT_EQ(val.size(), 1u);
  ASSERT_EQ(key.size(), 1u);
  EXPECT_EQ(train[0].short_name(), "0000/000001");
  EXPECT_EQ(val[0].short_name(), "0001/000001");
  EXPECT_EQ(key[0].short_name(), "0002/000001");
  EXPECT_EQ(read_split_list(o.out / "train_data_list.txt"), train);
  EXPECT_EQ(read_split_list(o.out / "test_data_list.txt"), key);
}

TEST(SynthDataset, SplitListsAndModelFiles) {
  const fs::path root = small_dataset();
  const auto train = read_split_list(root / "image_sets" / "train.txt");
  const auto key = read_split_list(root / "image_sets" / "keyframe.txt");
  ASSERT_EQ(train.size(), 4u);
  ASSERT_EQ(key.size(), 2u);
  EXPECT_EQ(key[0].rel(), "data/0002/000001");  // the last sequence is the test sequence
  EXPECT_EQ(train[0].short_name(), "0000/000001");
  EXPECT_EQ(read_split_list(root / "train_data_list.txt"), train);
  EXPECT_EQ(read_split_list(root / "test_data_list.txt"), key);
  EXPECT_EQ(kg::synth_test::read_file(root / "test_data_list.txt").substr(0, 16), "data/0002/000001");
  EXPECT_EQ(resolve_split(root, "keyframe"), root / "image_sets" / "keyframe.txt");
  // classes.txt: YCB-Video's 21 names in id order, one a line, although this dataset uses six of them.
  std::istringstream classes(kg::synth_test::read_file(root / "image_sets" / "classes.txt"));
  std::vector<std::string> names;
  for (std::string line; std::getline(classes, line);) names.push_back(line);
  ASSERT_EQ(names.size(), 21u);
  EXPECT_EQ(names.front(), "002_master_chef_can");
  EXPECT_EQ(names.back(), "061_foam_brick");
  for (int c = 1; c <= 21; ++c) EXPECT_EQ(names[c - 1], ycb_class_name(c)) << "line " << c;
  for (int c : {2, 5, 10, 13, 14, 19}) {
    const std::string n(ycb_class_name(c));
    const fs::path dir = root / "models" / n;
    for (const char* f : {"points.xyz", "textured.obj", "textured.mtl", "texture_map.png"})
      EXPECT_TRUE(fs::exists(dir / f)) << dir / f;
    EXPECT_NE(kg::synth_test::read_file(dir / "textured.mtl").find("map_Kd texture_map.png"),
              std::string::npos);
    const ObjectModel m = load_object_model(ModelPaths{root, {}}, c);
    EXPECT_EQ(m.keypoints.rows(), 8);
    // Corners file: FFB6D order, and equal to the box of the built-in mesh.
    const Points3 expect = bbox_corners(make_ycb_object(c));
    EXPECT_LT((m.corners - expect).cwiseAbs().maxCoeff(), 1e-7);
    EXPECT_LT(m.corners(0, 2), m.corners(1, 2));  // (minx,miny,minz) then (minx,miny,maxz)
    EXPECT_LT(m.corners(0, 1), m.corners(2, 1));
    EXPECT_LT(m.corners(0, 0), m.corners(4, 0));
  }
  EXPECT_FALSE(fs::exists(root / "models" / "002_master_chef_can")) << "unused class written";
  const std::string info = kg::synth_test::read_file(root / "keypoints" / "keypoints_info.txt");
  EXPECT_NE(info.find("025_mug"), std::string::npos);
}

TEST(SynthDataset, SameSeedGivesByteIdenticalFilesWhateverTheThreads) {
  auto a = kg::synth_test::small_options(kg::synth_test::fresh_dir("det_a"));
  auto b = a;
  b.out = kg::synth_test::fresh_dir("det_b");
  a.sequences = b.sequences = 2;
  a.frames = b.frames = 2;
  a.classes = b.classes = {3, 14, 16, 21};
  a.threads = 1;
  b.threads = 2;
  generate_dataset(a);
  generate_dataset(b);
  int files = 0;
  for (const auto& e : fs::recursive_directory_iterator(a.out)) {
    if (!e.is_regular_file()) continue;
    const fs::path rel = fs::relative(e.path(), a.out);
    ASSERT_TRUE(fs::exists(b.out / rel)) << rel;
    EXPECT_TRUE(kg::synth_test::read_file(e.path()) == kg::synth_test::read_file(b.out / rel))
        << rel << " differs";
    ++files;
  }
  EXPECT_GT(files, 40);
  // A different seed changes the images.
  auto c = a;
  c.out = kg::synth_test::fresh_dir("det_c");
  c.seed = a.seed + 1;
  c.sequences = 1;
  c.frames = 1;
  generate_dataset(c);
  EXPECT_NE(kg::synth_test::read_file(a.out / "data/0000/000001-color.png"),
            kg::synth_test::read_file(c.out / "data/0000/000001-color.png"));
}

TEST(SynthDataset, UserMeshDirectoryReplacesBuiltInObjects) {
  const fs::path mesh_dir = kg::synth_test::fresh_dir("meshes");
  // A user mesh in millimetres: the built-in mug scaled by 1000, in a YCB-style <class>/textured.obj folder.
  TexturedMesh mug = make_ycb_object(14, 256);
  transform_mesh(mug, Eigen::Affine3f(Eigen::Scaling(1000.f)));
  write_textured_obj(mesh_dir / "025_mug", mug);
  SynthOptions o = kg::synth_test::small_options(kg::synth_test::fresh_dir("user"));
  o.classes.clear();
  o.mesh_dir = mesh_dir;
  o.mesh_scale = 0.001;
  o.sequences = 1;
  o.frames = 1;
  generate_dataset(o);
  const YcbMeta meta = read_ycb_meta(frame_paths(o.out, FrameId{0, 1}).meta);
  ASSERT_EQ(meta.cls_indexes, std::vector<int>{14});
  const Points3 pts = read_xyz_file(o.out / "models" / "025_mug" / "points.xyz");
  EXPECT_LT(pts.cwiseAbs().maxCoeff(), 0.1);  // metres after --mesh-scale
  EXPECT_GT(pts.cwiseAbs().maxCoeff(), 0.03);
  const cv::Mat label = read_label_png(frame_paths(o.out, FrameId{0, 1}).label, {160, 120});
  EXPECT_GT(cv::countNonZero(label), 30);
}

TEST(SynthDataset, ReadsThroughTheYcbVideoDataset) {
  DatasetOptions d;
  d.root = small_dataset();
  d.split = "train";
  d.image_size = {160, 120};
  d.num_points = 1024;
  d.min_valid_points = 100;
  d.build_tables = false;
  YcbVideoDataset ds(d);
  ASSERT_EQ(ds.size(), 4u);
  const RawFrame raw = read_raw_frame(d.root, ds.frame(0), {160, 120});
  EXPECT_EQ(raw.meta.cls_indexes.size(), 4u);
  EXPECT_NO_THROW(ds.get(0));
}

}  // namespace

// kgpose_synth --format bop read back: the same scenes as the YCB layout through BopDataset, models_info.json
// with the shapes' symmetries, model points on the mesh, and the reader's errors.
#include <fstream>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "../../test_util.h"
#include "data/bop_dataset.h"
#include "data/bop_format.h"
#include "data/object_models.h"
#include "data/shape_symmetry.h"
#include "data/ycb_video.h"
#include "synth_test_util.h"

namespace {

namespace fs = std::filesystem;
using namespace kg::data;
using kg::synth_test::fresh_dir;

// small_options with one validation sequence: 4 sequences, train / val / test = 2 / 1 / 1.
synth::SynthOptions bop_options(const fs::path& out, synth::SynthFormat format) {
  synth::SynthOptions o = kg::synth_test::small_options(out);
  o.sequences = 4;
  o.val_sequences = 1;
  o.format = format;
  return o;
}

struct Roots {
  fs::path ycb, bop;
};

const Roots& roots() {
  static const Roots r = [] {
    Roots out{fresh_dir("bop_ycb"), fresh_dir("bop_bop")};
    synth::generate_dataset(bop_options(out.ycb, synth::SynthFormat::Ycb));
    synth::generate_dataset(bop_options(out.bop, synth::SynthFormat::Bop));
    return out;
  }();
  return r;
}

bool same_image(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() && cv::norm(a, b, cv::NORM_INF) == 0;
}

TEST(BopSynth, ReadsBackAsTheSameScenesAsTheYcbLayout) {
  const Roots& r = roots();
  const char* splits[] = {"train_pbr", "train_pbr", "val", "test"};  // sequences 0..3
  int frames = 0;
  for (int s = 0; s < 4; ++s) {
    const BopDataset bop(r.bop, splits[s], ycbv_bop_obj_ids());
    for (int f = 1; f <= 2; ++f) {
      const FrameId id{s, f};
      const RawFrame y = read_raw_frame(r.ycb, id, {160, 120});
      const RawFrame b = bop.read(id, {160, 120});
      SCOPED_TRACE(id.rel());
      EXPECT_TRUE(same_image(y.rgb, b.rgb));
      EXPECT_TRUE(same_image(y.depth, b.depth));
      EXPECT_TRUE(same_image(y.label, b.label));  // mask_visib composed by class
      ASSERT_EQ(y.meta.cls_indexes, b.meta.cls_indexes);
      for (size_t i = 0; i < y.meta.poses.size(); ++i)
        EXPECT_LT((y.meta.poses[i] - b.meta.poses[i]).cwiseAbs().maxCoeff(), 1e-12);
      EXPECT_LT((y.meta.K - b.meta.K).cwiseAbs().maxCoeff(), 1e-9);
      EXPECT_DOUBLE_EQ(b.meta.factor_depth, y.meta.factor_depth);
      ++frames;
    }
  }
  EXPECT_EQ(frames, 8);
  // The split folders list the frames of the YCB layout's lists; test is what test_targets_bop19.json names.
  EXPECT_EQ(BopDataset(r.bop, "train_pbr", ycbv_bop_obj_ids()).frames(),
            read_split_list(r.ycb / "image_sets" / "train.txt"));
  EXPECT_EQ(BopDataset(r.bop, "test", ycbv_bop_obj_ids()).frames(),
            read_split_list(r.ycb / "image_sets" / "keyframe.txt"));
}

TEST(BopSynth, ModelsInfoHoldsEachShapesBoxDiameterAndSymmetries) {
  const auto info = read_bop_models_info(roots().bop / "models" / "models_info.json");
  ASSERT_EQ(info.size(), 6u);  // classes 2, 5, 10, 13, 14, 19
  for (const auto& [obj, m] : info) {
    SCOPED_TRACE(obj);
    const ShapeSymmetry& s = shape_symmetry(obj);
    ASSERT_EQ(m.symmetries_discrete.size(), s.turns.size());
    for (size_t k = 0; k < s.turns.size(); ++k) {
      EXPECT_LT((m.symmetries_discrete[k].topLeftCorner<3, 3>() - s.turns[k]).cwiseAbs().maxCoeff(), 1e-9);
      EXPECT_EQ((m.symmetries_discrete[k].topRightCorner<3, 1>().norm()), 0.0);
    }
    EXPECT_EQ(m.symmetries_continuous.size(), s.axis ? 1u : 0u);
    // The diameter lies between the box's longest side and its diagonal.
    EXPECT_GE(m.diameter, m.size.maxCoeff() - 1e-9);
    EXPECT_LE(m.diameter, m.size.norm() + 1e-9);
  }
  EXPECT_EQ(info.at(13).symmetries_continuous.at(0).axis, Eigen::Vector3d::UnitZ());  // the bowl
  EXPECT_EQ(info.at(2).symmetries_discrete.size(), 3u);                               // the cracker box
  EXPECT_TRUE(info.at(10).symmetries_discrete.empty() && info.at(10).symmetries_continuous.empty());
}

TEST(BopSynth, ModelPointsLieOnTheMeshInMetres) {
  const fs::path root = roots().bop;
  const auto info = read_bop_models_info(root / "models" / "models_info.json");
  ModelPaths paths{root, {}, ycbv_bop_obj_ids()};
  const Points3 a = read_model_points(paths, 2), b = read_model_points(paths, 2);
  ASSERT_EQ(a.rows(), kBopModelPoints);
  EXPECT_EQ((a - b).cwiseAbs().maxCoeff(), 0.0);  // a fixed seed per class
  const BopModelInfo& m = info.at(2);
  for (int d = 0; d < 3; ++d) {
    EXPECT_GE(a.col(d).minCoeff(), m.min[d] - 1e-6);
    EXPECT_LE(a.col(d).maxCoeff(), m.min[d] + m.size[d] + 1e-6);
    EXPECT_GT(a.col(d).maxCoeff() - a.col(d).minCoeff(), 0.9 * m.size[d]);  // spread over the box
  }
  // The same surface as the YCB layout's points.xyz (another sample of it): the boxes agree to 2 mm.
  const Points3 y = read_xyz_file(roots().ycb / "models" / "003_cracker_box" / "points.xyz");
  EXPECT_LT((a.colwise().maxCoeff() - y.colwise().maxCoeff()).cwiseAbs().maxCoeff(), 2e-3);
  EXPECT_LT((a.colwise().minCoeff() - y.colwise().minCoeff()).cwiseAbs().maxCoeff(), 2e-3);
  EXPECT_NE(kg::test::error_message([&] { read_model_points(paths, 21); }).find("obj_000021.ply"),
            std::string::npos);
}

TEST(BopSynth, GtInfoCountsTheVisibleMaskAndTheWholeSilhouette) {
  const fs::path scene = roots().bop / "test" / "000003";
  const auto info = read_bop_scene_gt_info(scene / "scene_gt_info.json");
  const auto gt = read_bop_scene_gt(scene / "scene_gt.json");
  ASSERT_EQ(info.size(), 2u);
  for (const auto& [im, list] : info) {
    ASSERT_EQ(list.size(), gt.at(im).size());
    for (size_t i = 0; i < list.size(); ++i) {
      char name[32];
      std::snprintf(name, sizeof name, "%06d_%06d.png", im, static_cast<int>(i));
      const cv::Mat visib = read_mask_png(scene / "mask_visib" / name),
                    whole = read_mask_png(scene / "mask" / name);
      EXPECT_EQ(list[i].px_count_visib, cv::countNonZero(visib));
      EXPECT_GE(list[i].px_count_all, cv::countNonZero(whole));
      EXPECT_EQ(cv::countNonZero(visib & ~whole), 0);
      EXPECT_NEAR(list[i].visib_fract, double(list[i].px_count_visib) / list[i].px_count_all, 1e-12);
    }
  }
  const auto cams = read_bop_scene_camera(scene / "scene_camera.json");
  EXPECT_DOUBLE_EQ(cams.at(1).depth_scale_mm, 0.1);  // YCB-Video's 10000 units per metre
}

TEST(BopSynth, TheDatasetTrainsFromABopRoot) {
  DatasetOptions o;
  o.root = roots().bop;
  o.bop = true;
  o.split = "train_pbr";
  o.image_size = {160, 120};
  o.num_points = 2048;
  const YcbVideoDataset ds(o);
  ASSERT_EQ(ds.size(), 4u);
  const Sample s = ds.get(0);
  EXPECT_EQ(s.num_points, 2048);
  int64_t object_points = 0;
  for (int64_t l : s.labels) object_points += l > 0;
  EXPECT_GT(object_points, 100);
  ASSERT_GT(s.targets.num_instances, 0);
  const ObjectModel& m = ds.model(static_cast<int>(s.targets.cls_ids.at(0)));
  EXPECT_EQ(m.points.rows(), kBopModelPoints);
  EXPECT_EQ(m.keypoints.rows(), 8);
}

TEST(BopDataset, NamesWhatIsWrong) {
  const fs::path root = fresh_dir("bop_bad");
  fs::copy(roots().bop, root, fs::copy_options::recursive);
  EXPECT_NE(kg::test::error_message([&] {
              BopDataset(root, "train_real", ycbv_bop_obj_ids());
            }).find("no split folder 'train_real'"),
            std::string::npos);
  std::array<int, 21> twice = ycbv_bop_obj_ids();
  twice[1] = 1;
  EXPECT_NE(
      kg::test::error_message([&] { BopDataset(root, "test", twice); }).find("obj_id 1 is given to two"),
      std::string::npos);
  // Two instances of one object in an image: the label image could not tell them apart.
  const fs::path gt = root / "test" / "000003" / "scene_gt.json";
  std::string text = kg::synth_test::read_file(gt);
  const size_t a = text.find("[{") + 1, b = text.find("}", a) + 1;
  text.insert(b, "," + text.substr(a, b - a));
  std::ofstream(gt) << text;
  const BopDataset ds(root, "test", ycbv_bop_obj_ids());
  EXPECT_NE(kg::test::error_message([&] {
              ds.read({3, 1});
            }).find("two instances of obj_id"),
            std::string::npos);
  EXPECT_NE(kg::test::error_message([&] { ds.read({3, 9}); }).find("has no image 9"), std::string::npos);
  fs::remove(root / "test" / "000003" / "mask_visib" / "000002_000000.png");
  EXPECT_NE(kg::test::error_message([&] { ds.read({3, 2}); }).find("000002_000000.png"), std::string::npos);
}

}  // namespace

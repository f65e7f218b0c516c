// The BOP layout writer of kgpose_synth (data/synth/bop_writer.h).
#include "data/synth/bop_writer.h"

#include <algorithm>
#include <cmath>
#include <set>
#include <tuple>

#include <opencv2/core.hpp>

#include "core/check.h"
#include "data/image_io.h"
#include "data/object_models.h"
#include "data/shape_symmetry.h"
#include "data/synth/mesh_io.h"
#include "data/synth/rasterizer.h"

namespace kg::data::synth {

namespace fs = std::filesystem;

namespace {

// bop_toolkit's calc_2d_bbox of the set pixels of `mask` shifted by (-ox, -oy): x, y, width, height with
// width = x_max - x_min (not + 1), as its scene_gt_info.json has them; -1s for an empty mask.
std::array<int, 4> mask_box(const cv::Mat& mask, int ox, int oy) {
  int x1 = mask.cols, y1 = mask.rows, x2 = -1, y2 = -1;
  for (int y = 0; y < mask.rows; ++y) {
    const uint8_t* r = mask.ptr<uint8_t>(y);
    for (int x = 0; x < mask.cols; ++x)
      if (r[x]) {
        x1 = std::min(x1, x);
        x2 = std::max(x2, x);
        y1 = std::min(y1, y);
        y2 = std::max(y2, y);
      }
  }
  if (x2 < 0) return {-1, -1, -1, -1};
  return {x1 - ox, y1 - oy, x2 - x1, y2 - y1};
}

}  // namespace

BopSceneWriter::BopSceneWriter(fs::path root, const ObjectLibrary& lib, const SceneOptions& so)
    : root_(std::move(root)), lib_(lib), so_(so) {
  fs::create_directories(root_ / "models");
}

void BopSceneWriter::write_models(const std::vector<int>& classes,
                                  const std::array<bool, 21>& user_mesh) const {
  std::map<int, BopModelInfo> infos;
  for (int c : classes) {
    const TexturedMesh& m = *lib_[c - 1];
    const std::string stem = "obj_" + bop_id(c);
    write_bop_ply(root_ / "models" / (stem + ".ply"), root_ / "models" / (stem + ".png"), m);
    Points3 pts(static_cast<Eigen::Index>(m.num_vertices()), 3);
    for (size_t i = 0; i < m.num_vertices(); ++i)
      pts.row(static_cast<Eigen::Index>(i)) = m.positions[i].cast<double>().transpose();
    BopModelInfo info;
    info.diameter = model_diameter(pts);
    const Eigen::AlignedBox3f b = m.bounds();
    info.min = b.min().cast<double>();
    info.size = (b.max() - b.min()).cast<double>();
    if (!user_mesh[static_cast<size_t>(c - 1)]) {
      // The built-in shapes are centred at their bounding box, so every symmetry passes through the origin.
      const ShapeSymmetry& s = shape_symmetry(c);
      for (const Eigen::Matrix3d& R : s.turns) {
        Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
        // cos 90° is 6e-17, not 0: rounded to 12 digits, the file shows the exact 0s and ±1s.
        T.topLeftCorner<3, 3>() = R.unaryExpr([](double v) { return std::round(v * 1e12) / 1e12 + 0.0; });
        info.symmetries_discrete.push_back(T);
      }
      if (s.axis) info.symmetries_continuous.push_back({*s.axis, Eigen::Vector3d::Zero()});
    }
    infos[c] = info;
  }
  write_bop_models_info(root_ / "models" / "models_info.json", infos);
}

void BopSceneWriter::add_frame(const std::string& split, int scene_id, int im_id, const SynthFrame& fr) {
  const fs::path dir = root_ / split / bop_id(scene_id);
  for (const char* sub : {"rgb", "depth", "mask", "mask_visib"}) fs::create_directories(dir / sub);
  const std::string im = bop_id(im_id);
  write_color_png(dir / "rgb" / (im + ".png"), fr.color);
  write_depth_png(dir / "depth" / (im + ".png"), fr.depth);

  const int W = so_.width, H = so_.height, ox = W / 2, oy = H / 2;
  // The whole silhouette is rendered on a canvas twice the image's size, as bop_toolkit's calc_gt_info does,
  // so that px_count_all and bbox_obj count the parts outside the image too.
  PinholeCamera large = PinholeCamera::from_K(so_.K, 2 * W, 2 * H);
  large.cx += ox;
  large.cy += oy;
  const YcbMeta& meta = fr.meta;
  std::set<int> seen;
  std::vector<BopGtInstance> gt;
  std::vector<BopGtInfo> info;
  GBuffer gb;
  for (size_t i = 0; i < meta.cls_indexes.size(); ++i) {
    const int cls = meta.cls_indexes[i];
    KG_CHECK(seen.insert(cls).second, "BOP writer: class ", cls, " appears twice in frame ", im_id,
             " of scene ", scene_id);
    BopGtInstance g;
    g.obj_id = cls;
    g.R = meta.poses[i].leftCols<3>();
    g.t = meta.poses[i].col(3);
    gt.push_back(g);

    Eigen::Isometry3f pose = Eigen::Isometry3f::Identity();
    pose.matrix().topRows<3>() = meta.poses[i].cast<float>();
    rasterize(large, {{lib_[cls - 1].get(), pose, 0}}, gb);
    cv::Mat whole(2 * H, 2 * W, CV_8UC1, cv::Scalar(0));
    for (int p = 0; p < 4 * W * H; ++p)
      if (gb.item[p] >= 0) whole.data[p] = 255;
    const cv::Mat in_image = whole(cv::Rect(ox, oy, W, H)).clone();
    const cv::Mat visible = (fr.label == cls) & in_image;  // 255 where visible
    const std::string name = im + "_" + bop_id(static_cast<int>(i)) + ".png";
    write_label_png(dir / "mask" / name, in_image);
    write_label_png(dir / "mask_visib" / name, visible);

    BopGtInfo gi;
    gi.px_count_all = cv::countNonZero(whole);
    gi.px_count_valid = cv::countNonZero(in_image & (fr.depth > 0));
    gi.px_count_visib = cv::countNonZero(visible);
    gi.visib_fract = gi.px_count_all > 0 ? static_cast<double>(gi.px_count_visib) / gi.px_count_all : 0.0;
    gi.bbox_obj = gi.px_count_visib > 0 ? mask_box(whole, ox, oy) : std::array<int, 4>{-1, -1, -1, -1};
    gi.bbox_visib = mask_box(visible, 0, 0);
    info.push_back(gi);
  }
  BopCamera cam;
  cam.K = meta.K;
  cam.depth_scale_mm = 1000.0 / meta.factor_depth;
  std::lock_guard<std::mutex> lock(mutex_);
  Scene& s = scenes_[{split, scene_id}];
  s.gt[im_id] = std::move(gt);
  s.info[im_id] = std::move(info);
  s.camera[im_id] = cam;
  if (meta.rotation_translation_matrix) s.world_to_camera[im_id] = *meta.rotation_translation_matrix;
}

void BopSceneWriter::finish(const std::string& targets_split) const {
  std::lock_guard<std::mutex> lock(mutex_);
  std::vector<BopTarget> targets;
  for (const auto& [key, s] : scenes_) {
    const fs::path dir = root_ / key.first / bop_id(key.second);
    write_bop_scene_gt(dir / "scene_gt.json", s.gt);
    write_bop_scene_gt_info(dir / "scene_gt_info.json", s.info);
    write_bop_scene_camera(dir / "scene_camera.json", s.camera, s.world_to_camera);
    if (key.first != targets_split) continue;
    for (const auto& [im, list] : s.gt)
      for (const BopGtInstance& g : list) targets.push_back({key.second, im, g.obj_id, 1});
  }
  std::sort(targets.begin(), targets.end(), [](const BopTarget& a, const BopTarget& b) {
    return std::tie(a.scene_id, a.im_id, a.obj_id) < std::tie(b.scene_id, b.im_id, b.obj_id);
  });
  write_bop_targets(root_ / "test_targets_bop19.json", targets);
  BopDatasetCamera c;
  c.width = so_.width;
  c.height = so_.height;
  c.fx = so_.K(0, 0);
  c.fy = so_.K(1, 1);
  c.cx = so_.K(0, 2);
  c.cy = so_.K(1, 2);
  c.depth_scale_mm = 1000.0 / so_.sensor.factor_depth;
  write_bop_dataset_camera(root_ / "camera.json", c);
}

}  // namespace kg::data::synth

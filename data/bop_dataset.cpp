// BOP-format splits read as RawFrames (data/bop_dataset.h).
#include "data/bop_dataset.h"

#include <algorithm>
#include <set>

#include "core/check.h"
#include "data/image_io.h"
#include "data/ycb_meta.h"

namespace kg::data {

namespace fs = std::filesystem;

namespace {

bool is_number(const std::string& s) {
  return !s.empty() && s.size() <= 9 && s.find_first_not_of("0123456789") == std::string::npos;
}

}  // namespace

std::array<int, 21> ycbv_bop_obj_ids() {
  std::array<int, 21> t{};
  for (int k = 0; k < 21; ++k) t[static_cast<size_t>(k)] = k + 1;
  return t;
}

bool is_bop_root(const fs::path& root) { return fs::exists(root / "models" / "models_info.json"); }

BopDataset::BopDataset(fs::path root, std::string split, const std::array<int, 21>& obj_ids)
    : root_(std::move(root)), split_(std::move(split)), obj_ids_(obj_ids) {
  std::set<int> seen;
  for (int o : obj_ids_)
    KG_CHECK(o == 0 || (o >= 1 && seen.insert(o).second), "BOP object table: obj_id ", o,
             o >= 1 ? " is given to two classes" : " is not a positive id");
  KG_CHECK(!seen.empty(), "BOP object table: no class has an obj_id");
  const fs::path dir = root_ / split_;
  KG_CHECK(fs::is_directory(dir), "BOP dataset ", root_, ": no split folder '", split_,
           "' (expected e.g. train_pbr, train_real, val or test)");
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (e.is_directory() && is_number(name)) scene_ids_.push_back(std::stoi(name));
  }
  std::sort(scene_ids_.begin(), scene_ids_.end());
  KG_CHECK(!scene_ids_.empty(), "BOP split ", dir, " has no scene folder (expected 000000, 000001, ...)");
}

fs::path BopDataset::scene_dir(int scene_id) const { return root_ / split_ / bop_id(scene_id); }

int BopDataset::class_of(int obj_id) const {
  for (int k = 0; k < 21; ++k)
    if (obj_ids_[static_cast<size_t>(k)] == obj_id) return k + 1;
  return 0;
}

const BopDataset::Scene& BopDataset::scene(int scene_id) const {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    const auto it = scenes_.find(scene_id);
    if (it != scenes_.end()) return *it->second;
  }
  // Parsed outside the lock: two threads may parse one scene at once; the first to finish is kept.
  const fs::path dir = scene_dir(scene_id);
  KG_CHECK(fs::is_directory(dir), "BOP split ", root_ / split_, " has no scene ", bop_id(scene_id));
  auto s = std::make_shared<Scene>();
  s->gt = read_bop_scene_gt(dir / "scene_gt.json");
  s->camera = read_bop_scene_camera(dir / "scene_camera.json");
  std::lock_guard<std::mutex> lock(mutex_);
  return *scenes_.emplace(scene_id, std::move(s)).first->second;
}

std::vector<FrameId> BopDataset::frames() const {
  std::vector<FrameId> out;
  const fs::path targets = root_ / "test_targets_bop19.json";
  if (split_ == "test" && fs::exists(targets)) {
    std::set<std::pair<int, int>> images;
    for (const BopTarget& t : read_bop_targets(targets))
      if (std::binary_search(scene_ids_.begin(), scene_ids_.end(), t.scene_id))
        images.insert({t.scene_id, t.im_id});
    for (const auto& [s, im] : images) out.push_back({s, im});
    KG_CHECK(!out.empty(), targets, " names no image of the scenes in ", root_ / split_);
    return out;
  }
  for (int s : scene_ids_)
    for (const auto& [im, list] : scene(s).gt) out.push_back({s, im});
  KG_CHECK(!out.empty(), "BOP split ", root_ / split_, ": scene_gt.json lists no image");
  return out;
}

YcbMeta BopDataset::meta_of(const FrameId& id, std::vector<size_t>* gt_index) const {
  const Scene& sc = scene(id.sequence);
  const fs::path gt_file = scene_dir(id.sequence) / "scene_gt.json";
  const auto gt = sc.gt.find(id.frame);
  KG_CHECK(gt != sc.gt.end(), gt_file, " has no image ", id.frame);
  const auto cam = sc.camera.find(id.frame);
  KG_CHECK(cam != sc.camera.end(), scene_dir(id.sequence) / "scene_camera.json", " has no image ", id.frame);
  YcbMeta meta;
  meta.K = cam->second.K;
  meta.has_intrinsic = true;
  // A depth value times depth_scale is millimetres; YCB's factor_depth divides it into metres.
  meta.factor_depth = 1000.0 / cam->second.depth_scale_mm;
  std::set<int> classes;
  std::vector<Eigen::Vector2d> centres;
  for (size_t i = 0; i < gt->second.size(); ++i) {
    const BopGtInstance& g = gt->second[i];
    const int cls = class_of(g.obj_id);
    if (cls == 0) continue;
    KG_CHECK(classes.insert(cls).second, gt_file, ": image ", id.frame, " has two instances of obj_id ",
             g.obj_id, "; kgpose tells the instances of a frame apart by class (one per class)");
    meta.cls_indexes.push_back(cls);
    Pose34 P;
    P.leftCols<3>() = g.R;
    P.col(3) = g.t;
    meta.poses.push_back(P);
    const Eigen::Vector3d uv = meta.K * g.t;
    centres.push_back(uv.head<2>() / uv.z());
    if (gt_index) gt_index->push_back(i);
  }
  meta.center.resize(static_cast<Eigen::Index>(centres.size()), 2);
  for (size_t i = 0; i < centres.size(); ++i)
    meta.center.row(static_cast<Eigen::Index>(i)) = centres[i].transpose();
  check_meta_poses(meta, gt_file);
  return meta;
}

YcbMeta BopDataset::annotations(const FrameId& id) const { return meta_of(id, nullptr); }

fs::path BopDataset::colour_path(const FrameId& id) const {
  const fs::path dir = scene_dir(id.sequence);
  const std::string im = bop_id(id.frame);
  for (const fs::path& p :
       {dir / "rgb" / (im + ".png"), dir / "rgb" / (im + ".jpg"), dir / "gray" / (im + ".png")})
    if (fs::exists(p)) return p;
  KG_FAIL("BOP image ", im, " of ", dir, ": no rgb/", im, ".png, rgb/", im, ".jpg or gray/", im, ".png");
}

RawFrame BopDataset::read(const FrameId& id, ImageSize expect) const {
  const fs::path dir = scene_dir(id.sequence);
  const std::string im = bop_id(id.frame);
  RawFrame f;
  f.id = id;
  f.paths.meta = dir / "scene_gt.json";
  std::vector<size_t> gt_index;
  f.meta = meta_of(id, &gt_index);
  f.paths.color = colour_path(id);
  f.paths.depth = dir / "depth" / (im + ".png");
  f.paths.label = dir / "mask_visib";
  if ((expect.width <= 0 || expect.height <= 0) && f.paths.color.extension() == ".png")
    check_frame_sizes(f.paths.color, f.paths.depth);
  f.rgb = read_color_image(f.paths.color, expect, true);
  const ImageSize sz{f.rgb.cols, f.rgb.rows};
  f.depth = read_depth_png(f.paths.depth, sz);
  f.label = cv::Mat(sz.height, sz.width, CV_8UC1, cv::Scalar(0));
  for (size_t k = 0; k < gt_index.size(); ++k) {
    const cv::Mat mask =
        read_mask_png(dir / "mask_visib" / (im + "_" + bop_id(static_cast<int>(gt_index[k])) + ".png"), sz);
    f.label.setTo(f.meta.cls_indexes[k], mask > 0);
  }
  return f;
}

}  // namespace kg::data

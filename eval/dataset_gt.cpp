// Loads the ground truth of a split (meta files) and the model points of the classes it contains.
#include "eval/dataset_gt.h"

#include <algorithm>
#include <set>

#include "core/check.h"
#include "data/bop_dataset.h"
#include "data/ycb_meta.h"

namespace kg::eval {

namespace fs = std::filesystem;

long DatasetGt::find(int scene_id, int im_id) const {
  auto it = index.find({scene_id, im_id});
  return it == index.end() ? -1 : static_cast<long>(it->second);
}

FrameGt frame_gt_of(const data::YcbMeta& meta, const std::string& frame) {
  FrameGt g;
  g.frame = frame;
  for (size_t k = 0; k < meta.cls_indexes.size(); ++k) {
    GtObject obj;
    obj.class_id = meta.cls_indexes[k];
    obj.pose.R = meta.poses[k].leftCols<3>();
    obj.pose.t = meta.poses[k].col(3);
    g.objects.push_back(obj);
  }
  return g;
}

namespace {

DatasetGt load_bop_gt(const fs::path& root, const std::string& split, std::array<int, 21> obj_ids,
                      const std::function<void(size_t, size_t)>& progress) {
  if (std::all_of(obj_ids.begin(), obj_ids.end(), [](int o) { return o == 0; }))
    obj_ids = data::ycbv_bop_obj_ids();
  const data::BopDataset ds(root, split, obj_ids);
  DatasetGt out;
  out.root = root;
  out.bop = true;
  out.models = {root, {}, obj_ids};
  out.split_file = root / split;
  out.frames = ds.frames();
  out.gt.resize(out.frames.size());
  out.K.resize(out.frames.size());
  out.colour.resize(out.frames.size());
  for (size_t i = 0; i < out.frames.size(); ++i) {
    const data::FrameId& id = out.frames[i];
    out.index.emplace(std::make_pair(id.sequence, id.frame), i);
    const data::YcbMeta meta = ds.annotations(id);
    out.gt[i] = frame_gt_of(meta, data::bop_id(id.sequence) + "/" + data::bop_id(id.frame));
    out.K[i] = meta.K;
    out.colour[i] = ds.colour_path(id);
    if (progress && ((i + 1) % 256 == 0 || i + 1 == out.frames.size())) progress(i + 1, out.frames.size());
  }
  return out;
}

}  // namespace

DatasetGt load_dataset_gt(const fs::path& root, const std::string& split,
                          const std::function<void(size_t, size_t)>& progress,
                          const std::array<int, 21>& bop_obj_ids) {
  KG_CHECK(fs::is_directory(root), "dataset root ", root, " does not exist or is not a folder");
  if (data::is_bop_root(root)) return load_bop_gt(root, split, bop_obj_ids, progress);
  DatasetGt out;
  out.root = root;
  out.models.root = root;
  out.split_file = data::resolve_split(root, split);
  out.frames = data::read_split_list(out.split_file);
  KG_CHECK(!out.frames.empty(), "split list ", out.split_file, " holds no frame");
  KG_CHECK(fs::is_directory(root / "data"), "dataset root ", root,
           " has no data/ folder (expected data/NNNN/", "NNNNNN-meta.mat for the frames of ", out.split_file,
           ")");
  out.gt.resize(out.frames.size());
  out.K.resize(out.frames.size());
  out.colour.resize(out.frames.size());
  for (size_t i = 0; i < out.frames.size(); ++i) {
    const data::FrameId& id = out.frames[i];
    KG_CHECK(!id.synthetic(), "split list ", out.split_file, " names the synthetic frame ", id.short_name(),
             ": evaluation uses real frames data/NNNN/NNNNNN (BOP scene_id = sequence, im_id = frame)");
    const auto [it, inserted] = out.index.try_emplace({id.sequence, id.frame}, i);
    KG_CHECK(inserted, "split list ", out.split_file, " names frame ", id.short_name(), " twice");
    const fs::path meta_path = data::frame_paths(root, id).meta;
    const data::YcbMeta meta = data::read_ycb_meta(meta_path);
    data::check_meta_poses(meta, meta_path);  // a scaled R or millimetres would be scored without complaint
    out.gt[i] = frame_gt_of(meta, id.short_name());
    out.K[i] = meta.K;
    out.colour[i] = data::frame_paths(root, id).color;
    if (progress && ((i + 1) % 256 == 0 || i + 1 == out.frames.size())) progress(i + 1, out.frames.size());
  }
  return out;
}

ModelSet load_model_set(const fs::path& root, const std::vector<int>& class_ids) {
  data::ModelPaths paths;
  paths.root = root;
  return load_model_set(paths, class_ids);
}

ModelSet load_model_set(const data::ModelPaths& paths, const std::vector<int>& class_ids) {
  KG_CHECK(fs::is_directory(paths.root / "models"), "dataset root ", paths.root,
           " has no models/ folder (expected ",
           paths.bop() ? "models/obj_NNNNNN.ply" : "models/<class>/points.xyz", ")");
  ModelSet set;
  for (int id : class_ids) {
    const fs::path file = paths.points(id);
    const data::Points3 pts = data::read_model_points(paths, id);
    data::check_model_extent(pts, file.string());  // millimetres would score every instance 0
    set.emplace(id, ModelPoints(pts, file.string()));
  }
  return set;
}

ModelSet make_model_set(const data::ObjectModelSet& models, const std::vector<int>& class_ids) {
  ModelSet set;
  for (int id : class_ids) {
    set.emplace(id, ModelPoints(models.get(id).points, "model points of class " + std::to_string(id)));
  }
  return set;
}

std::vector<int> gt_class_ids(const DatasetGt& gt) {
  std::set<int> ids;
  for (const FrameGt& f : gt.gt)
    for (const GtObject& o : f.objects) ids.insert(o.class_id);
  return {ids.begin(), ids.end()};
}

}  // namespace kg::eval

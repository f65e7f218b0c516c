// Ground truth of a dataset root for a split: frame ids, per-frame objects and K, and the model points of the
// classes that occur (read through kg::data: ycb_split, ycb_meta, object_models, or bop_dataset for a BOP
// root).
#pragma once

#include <array>
#include <filesystem>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "data/object_models.h"
#include "data/ycb_meta.h"
#include "data/ycb_split.h"
#include "eval/scoring.h"

namespace kg::eval {

struct DatasetGt {
  std::filesystem::path root;
  std::filesystem::path split_file;             // the list that was read
  std::vector<data::FrameId> frames;            // in split order
  std::vector<FrameGt> gt;                      // gt[i] belongs to frames[i]
  std::vector<Eigen::Matrix3d> K;               // colour intrinsics of frames[i]
  std::vector<std::filesystem::path> colour;    // colour image of frames[i]
  data::ModelPaths models;                      // where the model points are (a BOP root's table too)
  bool bop = false;                             // a BOP root: split is a split folder
  std::map<std::pair<int, int>, size_t> index;  // (sequence, frame) → i
  /// Index of (scene_id, im_id) in frames, or -1.
  long find(int scene_id, int im_id) const;
};

/// The ground truth of one frame's annotations (every object of `meta`, in its order), named `frame`.
FrameGt frame_gt_of(const data::YcbMeta& meta, const std::string& frame);

/// Reads the split list (resolve_split: "keyframe" → image_sets/keyframe.txt, "test" → test_data_list.txt,
/// other names → image_sets/<name>.txt or a path) and every frame's -meta.mat. A BOP root
/// (data::is_bop_root) is read through data::BopDataset instead: `split` is its split folder (test: the
/// images of test_targets_bop19.json) and bop_obj_ids maps its objects to classes. progress(done, total) is
/// called now and then when set. Throws kg::Error naming the missing part: the root, the split list (with the
/// paths tried), a frame's -meta.mat or scene file, or a duplicated frame in the list.
DatasetGt load_dataset_gt(const std::filesystem::path& root, const std::string& split,
                          const std::function<void(size_t, size_t)>& progress = {},
                          const std::array<int, 21>& bop_obj_ids = {});

/// Model points (ROOT/models/<class>/points.xyz, or a BOP root's models/obj_NNNNNN.ply) of the given class
/// ids, each with its k-d tree, built once. Throws kg::Error naming the missing file.
ModelSet load_model_set(const data::ModelPaths& paths, const std::vector<int>& class_ids);
ModelSet load_model_set(const std::filesystem::path& root, const std::vector<int>& class_ids);

/// A ModelSet (k-d trees built once) from already loaded models, e.g. the trainer's ObjectModelSet, for the
/// given class ids. Throws kg::Error when a class is not loaded in `models`.
ModelSet make_model_set(const data::ObjectModelSet& models, const std::vector<int>& class_ids);

/// The class ids occurring in the ground truth, ascending.
std::vector<int> gt_class_ids(const DatasetGt& gt);

}  // namespace kg::eval

// One split of a BOP-format dataset (bop_toolkit's docs/bop_datasets_format.md) read as the YCB pipeline's
// frames: data.kind: bop. A frame is (scene_id, im_id), held in FrameId as (sequence, frame); its RawFrame
// has the colour image of rgb/ (PNG or JPEG) or gray/, the depth of depth/, a label image of class ids
// composed from mask_visib/, and the poses, K and depth scale of the scene's JSON files. Object ids become
// class ids through a table (BOP's YCB-V numbers its objects as YCB's classes 1..21).
#pragma once

#include <array>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "data/bop_format.h"
#include "data/ycb_video.h"

namespace kg::data {

/// The identity table of BOP's YCB-V: class k is obj_id k.
std::array<int, 21> ycbv_bop_obj_ids();

/// Whether `root` is a BOP-format root (it has models/models_info.json): how kgpose_data inspect and
/// kgpose_eval --dataset tell the layouts apart.
bool is_bop_root(const std::filesystem::path& root);

class BopDataset {
 public:
  /// root: the dataset root (models/, camera.json, the split folders); split: a split folder (train_pbr,
  /// train_real, val, test, ...); obj_ids[k - 1]: the obj_id of class k (0: not in the dataset). Throws
  /// kg::Error when the split folder is missing or has no scene folder, or the table repeats an obj_id.
  BopDataset(std::filesystem::path root, std::string split, const std::array<int, 21>& obj_ids);

  /// Every annotated image of the split's scenes (scene_gt.json), in (scene, image) order; for the test
  /// split, when ROOT/test_targets_bop19.json exists, only the images it names (BOP scores those).
  std::vector<FrameId> frames() const;

  /// Reads one image (thread-safe; each scene's JSON files are parsed once). Instances of objects outside
  /// the table are left out (their pixels are background). Throws kg::Error naming the file on a missing or
  /// bad file, an image without an entry in scene_gt.json or scene_camera.json, sizes that disagree
  /// (`expect`: {0, 0} = any), or two instances of one class (the pipeline tells instances apart by class).
  RawFrame read(const FrameId& id, ImageSize expect = {0, 0}) const;

  /// The image's annotations alone (read's meta, without reading an image): classes, poses, K, depth factor.
  /// Throws as read does on a missing entry, two instances of a class or a pose that is not one.
  YcbMeta annotations(const FrameId& id) const;

  /// The image's colour file: rgb/IIIIII.png, rgb/IIIIII.jpg or gray/IIIIII.png, the first that exists.
  /// Throws kg::Error naming the three when none does.
  std::filesystem::path colour_path(const FrameId& id) const;

  /// The class of obj_id (0 when the table has no such object).
  int class_of(int obj_id) const;
  const std::filesystem::path& root() const { return root_; }
  std::filesystem::path scene_dir(int scene_id) const;

 private:
  struct Scene {
    std::map<int, std::vector<BopGtInstance>> gt;
    std::map<int, BopCamera> camera;
  };
  const Scene& scene(int scene_id) const;
  /// annotations(id), with the scene_gt.json index of each kept instance in gt_index when given.
  YcbMeta meta_of(const FrameId& id, std::vector<size_t>* gt_index) const;

  std::filesystem::path root_;
  std::string split_;
  std::array<int, 21> obj_ids_{};
  std::vector<int> scene_ids_;
  mutable std::mutex mutex_;
  mutable std::map<int, std::shared_ptr<const Scene>> scenes_;
};

}  // namespace kg::data

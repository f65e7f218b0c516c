// kgpose_synth --format bop: the synthetic scenes in the BOP layout (bop_toolkit's
// docs/bop_datasets_format.md, the "BOP-scenewise" format), so that BOP users get a built-in dataset and
// data.kind: bop is tested end to end.
//   models/obj_NNNNNN.ply, obj_NNNNNN.png   the mesh in millimetres with normals and uvs, its texture
//   models/models_info.json                 diameter, 3D box, the shape's symmetries (data/shape_symmetry.h)
//   SPLIT/SSSSSS/rgb/IIIIII.png             colour; depth/IIIIII.png: uint16, value x depth_scale = mm
//   SPLIT/SSSSSS/mask/IIIIII_GGGGGG.png     the object's whole silhouette in the image (0 / 255);
//                mask_visib/...             its visible part (the z-buffer's, not a depth test)
//   SPLIT/SSSSSS/scene_gt.json, scene_gt_info.json, scene_camera.json (with cam_R_w2c, cam_t_w2c)
//   camera.json, test_targets_bop19.json    (every object of every test image)
//   keypoints/                              kgpose's keypoint files, as in the YCB layout (BOP has none)
// obj_id is the YCB class id (BOP's YCB-V numbering), scene_id the sequence number, im_id the frame number
// (from 1, as the YCB layout's frames); the sequences of each split go to train_pbr/, val/ and test/.
#pragma once

#include <array>
#include <filesystem>
#include <map>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include "data/bop_format.h"
#include "data/synth/scene.h"

namespace kg::data::synth {

class BopSceneWriter {
 public:
  /// root: the dataset root (created); lib: the meshes; so: the camera (K, width, height).
  BopSceneWriter(std::filesystem::path root, const ObjectLibrary& lib, const SceneOptions& so);

  /// models/obj_NNNNNN.ply and .png of each class and models_info.json; symmetries only for the built-in
  /// shapes (`user_mesh[c - 1]` true: a user's mesh, whose symmetries are unknown).
  void write_models(const std::vector<int>& classes, const std::array<bool, 21>& user_mesh) const;

  /// One frame's images and masks; its annotations are kept for finish(). Thread-safe. Throws kg::Error
  /// when a class appears twice in the frame (the label image could not tell the instances apart).
  void add_frame(const std::string& split, int scene_id, int im_id, const SynthFrame& frame);

  /// Each scene's scene_gt.json, scene_gt_info.json and scene_camera.json, camera.json and
  /// test_targets_bop19.json (the frames of split `targets_split`).
  void finish(const std::string& targets_split) const;

 private:
  struct Scene {
    std::map<int, std::vector<BopGtInstance>> gt;
    std::map<int, std::vector<BopGtInfo>> info;
    std::map<int, BopCamera> camera;
    std::map<int, Eigen::Matrix<double, 3, 4>> world_to_camera;
  };
  std::filesystem::path root_;
  const ObjectLibrary& lib_;
  SceneOptions so_;
  mutable std::mutex mutex_;
  std::map<std::pair<std::string, int>, Scene> scenes_;
};

}  // namespace kg::data::synth

// The BOP benchmark's annotation files (bop_toolkit's docs/bop_datasets_format.md, the "BOP-scenewise"
// layout): models_info.json, and per scene folder scene_gt.json, scene_gt_info.json, scene_camera.json; the
// dataset's test_targets_bop19.json. Units are converted on reading: BOP's millimetres become metres here,
// and a depth PNG's value times depth_scale is millimetres.
#pragma once

#include <array>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace kg::data {

/// One object model's entry of models_info.json, in metres.
struct BopModelInfo {
  double diameter = 0;  // the largest distance between two model vertices
  Eigen::Vector3d min = Eigen::Vector3d::Zero(), size = Eigen::Vector3d::Zero();  // 3D bounding box
  std::vector<Eigen::Matrix4d> symmetries_discrete;                               // x -> R x + t, t in metres
  struct Continuous {
    Eigen::Vector3d axis, offset;  // offset in metres
  };
  std::vector<Continuous> symmetries_continuous;
};

/// models_info.json: obj_id -> info. Throws kg::Error naming the file and the object when it is not valid
/// JSON, an id is not a positive integer, or a field is missing, of the wrong type or out of range (diameter
/// <= 0, a symmetry that is not 16 numbers with a rotation in its top left, an axis of length 0).
std::map<int, BopModelInfo> read_bop_models_info(const std::filesystem::path& path);

/// One annotated instance of scene_gt.json, pose in metres.
struct BopGtInstance {
  int obj_id = 0;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();  // model -> camera
  Eigen::Vector3d t = Eigen::Vector3d::Zero();      // metres
};

/// scene_gt.json: im_id -> instances in file order (their index is the GTID of the masks IMID_GTID.png).
/// Throws kg::Error naming the file and the image when a field is missing or wrong (R not a rotation to
/// 1e-3).
std::map<int, std::vector<BopGtInstance>> read_bop_scene_gt(const std::filesystem::path& path);

/// One image's entry of scene_camera.json.
struct BopCamera {
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  double depth_scale_mm = 1.0;  // a depth PNG value times this is millimetres
};

/// scene_camera.json: im_id -> camera. Throws kg::Error naming the file and the image when cam_K or
/// depth_scale is missing or not positive / finite.
std::map<int, BopCamera> read_bop_scene_camera(const std::filesystem::path& path);

/// One instance's entry of scene_gt_info.json.
struct BopGtInfo {
  std::array<int, 4> bbox_obj{}, bbox_visib{};  // x, y, width, height (-1s when not visible)
  int px_count_all = 0, px_count_valid = 0, px_count_visib = 0;
  double visib_fract = 0;
};

/// scene_gt_info.json: im_id -> per-instance info (scene_gt.json's order).
std::map<int, std::vector<BopGtInfo>> read_bop_scene_gt_info(const std::filesystem::path& path);

/// One entry of test_targets_bop19.json: estimate inst_count instances of obj_id in image im_id of scene_id.
struct BopTarget {
  int scene_id = 0, im_id = 0, obj_id = 0, inst_count = 0;
};
std::vector<BopTarget> read_bop_targets(const std::filesystem::path& path);

/// "000048": a BOP scene, image or object id as its file and folder names write it.
std::string bop_id(int id);

/// The dataset-wide camera.json: the image size and intrinsics of every image (kgpose_synth writes one
/// camera).
struct BopDatasetCamera {
  int width = 0, height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0, depth_scale_mm = 1.0;
};

// Writers of the same files, as bop_toolkit's inout.save_* writes them: one line per image or object id in
// numeric order, each value with sorted keys; metres become millimetres. Atomic (temporary file + rename);
// throw kg::Error naming the file when it cannot be written.
void write_bop_models_info(const std::filesystem::path& path, const std::map<int, BopModelInfo>& models);
void write_bop_scene_gt(const std::filesystem::path& path,
                        const std::map<int, std::vector<BopGtInstance>>& scene_gt);
/// cam_R_w2c / cam_t_w2c (the world in the camera's frame, t in metres) are written when `world_to_camera`
/// holds the image.
void write_bop_scene_camera(const std::filesystem::path& path, const std::map<int, BopCamera>& cameras,
                            const std::map<int, Eigen::Matrix<double, 3, 4>>& world_to_camera = {});
void write_bop_scene_gt_info(const std::filesystem::path& path,
                             const std::map<int, std::vector<BopGtInfo>>& info);
void write_bop_targets(const std::filesystem::path& path, const std::vector<BopTarget>& targets);
void write_bop_dataset_camera(const std::filesystem::path& path, const BopDatasetCamera& camera);

}  // namespace kg::data

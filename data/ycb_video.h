// YcbVideoDataset: a split of a YCB-Video root (original layout) -> preprocessed Samples.
// Reading, hole filling, normals, sampling, tables and targets run here; threading is the DataLoader's.
#pragma once

#include <array>
#include <filesystem>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include <opencv2/core/mat.hpp>

#include "core/random.h"
#include "data/depth_fill.h"
#include "data/image_io.h"
#include "data/neighbours.h"
#include "data/normals.h"
#include "data/object_models.h"
#include "data/sample.h"
#include "data/transforms.h"
#include "data/ycb_meta.h"
#include "data/ycb_split.h"

namespace kg::data {

/// One frame as stored on disk.
struct RawFrame {
  FrameId id;
  FramePaths paths;
  cv::Mat rgb;    ///< CV_8UC3 RGB
  cv::Mat depth;  ///< CV_16UC1 raw
  cv::Mat label;  ///< CV_8UC1 class ids
  YcbMeta meta;
};

/// Reads and checks one frame: all images of `expect` size (0 = the colour image's size), labels ≤ 21.
/// Throws kg::Error naming the file and what was wrong.
RawFrame read_raw_frame(const std::filesystem::path& root, const FrameId& id, ImageSize expect = {640, 480});

struct DatasetOptions {
  std::filesystem::path root;
  /// Split name or list path (see resolve_split); ignored when `frames` is set. With `bop`, the split folder
  /// (train_pbr, test, ...; data/bop_dataset.h).
  std::string split = "train";
  /// A BOP-format root (data.kind: bop): frames, annotations and models come from its files, and
  /// bop_obj_ids[k - 1] is the obj_id of class k (0: not in the dataset).
  bool bop = false;
  std::array<int, 21> bop_obj_ids{};
  std::vector<FrameId> frames;
  std::filesystem::path keypoint_dir;  ///< default ROOT/keypoints
  ImageSize image_size = {640, 480};   ///< expected size on disk; {0,0} accepts any
  double input_scale = 1.0;            ///< e.g. 0.25 -> 160×120; K is scaled by the same factor
  int64_t num_points = 12800;
  int64_t min_valid_points = 400;  ///< fewer valid depth pixels (after filling) -> bad frame
  int max_instances = 22;
  bool fill_holes = true;
  DepthFillOptions fill;
  NormalOptions normals;  ///< ring is scaled by input_scale (at least 1)
  bool build_tables = true;
  /// Also every pixel as a point and its nearest sampled point (Sample::dense_points, dense_nearest): the
  /// object encoder's input at inference with model.object_dense.
  bool dense_pixels = false;
  NeighbourOptions neighbours;
  bool augment = false;  ///< training augmentation (transforms.h)
  AugmentOptions aug;
  /// Real frames used for the background paste of synthetic frames; default: the real frames of the list.
  std::vector<FrameId> background_frames;
  /// model() checks each object model's extent (check_model_extent: points in metres); `kgpose_data inspect`
  /// turns it off to report the mistake as a warning.
  bool check_model_units = true;
};

/// The preprocessing of one frame after reading (and augmentation): resize by opt.input_scale (colour
/// INTER_AREA, depth and labels nearest; K scaled alike), hole filling, normals, back-projection, sampling of
/// opt.num_points pixels with gen, the (N, 9) point features, the normalised image and the neighbour tables
/// (when opt.build_tables). rgb: 8-bit RGB, depth: float metres (0 = missing), label: 8-bit class ids or
/// empty (every point background), all of one size; K: intrinsics at that size. Targets and id are the
/// caller's. Throws kg::Error naming depth_name when the depth has no valid pixel or fewer than
/// opt.min_valid_points after filling, or when the images disagree.
Sample preprocess_frame(cv::Mat rgb, cv::Mat depth, cv::Mat label, Eigen::Matrix3d K,
                        const DatasetOptions& opt, Generator& gen, const std::string& depth_name);

class BopDataset;

class YcbVideoDataset {
 public:
  /// Reads the split list. Throws kg::Error when the root or the list is missing or the list is empty.
  explicit YcbVideoDataset(DatasetOptions opt);

  size_t size() const { return frames_.size(); }
  const FrameId& frame(size_t i) const { return frames_.at(i); }
  const std::vector<FrameId>& frames() const { return frames_; }
  /// Positions in frames() of real / synthetic frames.
  const std::vector<size_t>& real_indices() const { return real_; }
  const std::vector<size_t>& synthetic_indices() const { return syn_; }
  const DatasetOptions& options() const { return opt_; }

  /// Preprocesses frame i with the generator Generator::derive(seed, {epoch, key}) (key defaults to i);
  /// augmentation when options().augment. Thread-safe. Throws kg::Error naming the file on bad input.
  Sample get(size_t i, uint64_t seed = 0, uint64_t epoch = 0) const;
  /// Preprocesses `id` drawing all randomness (augmentation, point sampling) from gen.
  Sample load(const FrameId& id, Generator& gen, bool augment) const;

  /// The model of class cls, loaded on first use (thread-safe). Throws kg::Error naming the missing file.
  const ObjectModel& model(int cls) const;
  /// Where the models are (the BOP table included).
  const ModelPaths& model_paths() const { return model_paths_; }

  /// Reads frame `id` as stored (read_raw_frame, or BopDataset::read for a BOP root). Thread-safe.
  RawFrame read_raw(const FrameId& id, ImageSize expect) const;
  /// Frame `id`'s annotations without its images (its -meta.mat, or the BOP scene files), poses checked as
  /// read_raw checks them. Thread-safe.
  YcbMeta read_meta(const FrameId& id) const;

 private:
  DatasetOptions opt_;
  ModelPaths model_paths_;
  std::shared_ptr<const BopDataset> bop_;
  std::vector<FrameId> frames_;
  std::vector<size_t> real_, syn_;
  std::vector<FrameId> backgrounds_;
  mutable std::mutex model_mutex_;
  mutable std::array<std::shared_ptr<const ObjectModel>, 21> models_{};
};

}  // namespace kg::data

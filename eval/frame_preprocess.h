// One raw RGB-D frame of the user's own camera (no label image, no meta.mat ground truth) turned into the
// network's input Sample with the preprocessing of data::YcbVideoDataset::load: resize to the network's input
// size (intrinsics scaled alike), IP-Basic hole filling, normals, N sampled points, RandLA / pixel<->point
// tables. data/ offers this chain only for frames of a dataset root, so kgpose_infer and the latency bench
// use this copy of it (built from data's public functions; see docs for the request to move it into data/).
#pragma once

#include <filesystem>
#include <string>

#include <Eigen/Core>
#include <opencv2/core/mat.hpp>

#include "core/random.h"
#include "data/sample.h"
#include "data/ycb_video.h"

namespace kg::eval {

/// The images of one frame as read from disk.
struct RgbdImages {
  cv::Mat rgb;                                   // CV_8UC3, RGB order
  cv::Mat depth;                                 // CV_16UC1, raw sensor units (metres = value / depth scale)
  std::filesystem::path color_path, depth_path;  // for error messages
};

/// Reads a colour PNG (8-bit RGB/RGBA/grey) and a 16-bit single-channel depth PNG of the same size.
/// Throws kg::Error naming the file when it is missing, unreadable, of the wrong type (e.g. a depth PNG that
/// is not uint16), or when the two sizes differ.
RgbdImages read_rgbd_images(const std::filesystem::path& color, const std::filesystem::path& depth);

/// "fx,fy,cx,cy" (pixels; spaces allowed) -> K. Throws kg::Error quoting the text unless it holds exactly
/// four finite numbers with fx, fy > 0.
Eigen::Matrix3d parse_intrinsics(const std::string& text);

/// The resize factor that maps an image of width x height onto the network input net_width x net_height:
/// `configured` (the config's data.input_scale) when it does, else net_width / width when that also maps the
/// height (same aspect ratio, never enlarging). Throws kg::Error naming `what` (the file), its size and the
/// sizes it accepts otherwise.
double fit_input_scale(int width, int height, int64_t net_width, int64_t net_height, double configured,
                       const std::string& what);

/// A rectangle of an image, in pixels.
struct CropRect {
  int x = 0, y = 0, width = 0, height = 0;
};

/// The largest centred rectangle of a width x height image with the aspect ratio of net_width x net_height
/// (the whole image when it has that aspect ratio to the pixel): a 1280x720 frame for a 640x480 model gives
/// x 160, width 960.
CropRect centre_crop_to_aspect(int width, int height, int64_t net_width, int64_t net_height);

/// Both images cut to r (copies; r must lie inside them, else kg::Error naming the colour file) and K with
/// its principal point moved by (-r.x, -r.y): the same camera, so poses found in the crop are poses in the
/// full frame.
RgbdImages crop_images(const RgbdImages& images, const CropRect& r);
Eigen::Matrix3d crop_intrinsics(const Eigen::Matrix3d& K, const CropRect& r);

/// Preprocesses one frame with data::preprocess_frame, as YcbVideoDataset::load does (opt: the dataset
/// options of the model's config; opt.input_scale, num_points, fill, normals, neighbours, min_valid_points
/// are used, augmentation is not). K: intrinsics of `images` at their size; depth_scale: raw depth units per
/// metre (YCB: 10000). The sample's labels and targets are those of a frame without objects (all background),
/// so it batches with data::collate like a dataset sample. Randomness (point sampling) comes from gen. Throws
/// kg::Error naming images.depth_path when the depth has no valid pixel or fewer than opt.min_valid_points
/// after hole filling, or when depth_scale <= 0.
data::Sample preprocess_rgbd(const RgbdImages& images, const Eigen::Matrix3d& K, double depth_scale,
                             const data::DatasetOptions& opt, Generator& gen);

}  // namespace kg::eval

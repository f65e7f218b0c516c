// YCB-Video `-meta.mat` (MATLAB v5) read and write through libmatio, with the dataset's known quirks.
// Does not hold per-pixel data (vertmap is neither read nor written).
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace kg::data {

/// Object-to-camera pose [R | t], t in metres.
using Pose34 = Eigen::Matrix<double, 3, 4>;

/// The fields of one frame's -meta.mat that kgpose uses (reference/facts.md §1.3).
struct YcbMeta {
  /// 1-based class ids (1..21) of the objects in the frame, in the file's instance order.
  std::vector<int> cls_indexes;
  /// poses[i] is object i's object→camera [R|t]; same order and length as cls_indexes.
  std::vector<Pose34> poses;
  /// Colour-camera intrinsics. When the file has no `intrinsic_matrix`, this is K1 or K2 by the
  /// sequence rule (ycb_default_intrinsics) and has_intrinsic is false.
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  bool has_intrinsic = false;
  /// Depth PNG value / factor_depth = metres (10000 in YCB-Video).
  double factor_depth = 10000.0;
  /// (N, 2) pixel projection of each model origin; empty (0 rows) when the file has none.
  Eigen::MatrixX2d center;
  /// Camera motion [R|t] of the frame; absent in some (synthetic) frames.
  std::optional<Pose34> rotation_translation_matrix;
};

/// YCB-Video camera K1 (UW; sequences 0000-0059 and all data_syn) or K2 (CMU; sequences 0060-0091).
/// sequence_id < 0 means a synthetic (data_syn) frame, which uses K1.
Eigen::Matrix3d ycb_default_intrinsics(int sequence_id);

/// Sequence id of a frame path: the number of its parent folder for `data/NNNN/NNNNNN-meta.mat`, -1 when the
/// parent folder is not a number (e.g. `data_syn/`).
int ycb_sequence_id_of(const std::filesystem::path& frame_file);

/// Reads a -meta.mat. Accepts poses as 3×4×N or 3×4 (MATLAB drops the trailing singleton of a single-object
/// frame), cls_indexes of any numeric class and shape (N,1), (1,N) or N, a missing
/// rotation_translation_matrix and center, and a missing intrinsic_matrix (K by the K1/K2 rule of the
/// file's sequence id). factor_depth comes from the file and is required.
/// Throws kg::Error naming the file and the field when the file is missing, unreadable or truncated, a field
/// is missing or has an unexpected shape/type, a class id is outside 1..21, the numbers of poses and
/// classes differ, or a value is not finite.
YcbMeta read_ycb_meta(const std::filesystem::path& path);

/// The ground-truth check of training and evaluation (read_raw_frame, eval::load_dataset_gt): throws
/// kg::Error naming `path`, the pose and its class when a pose's R is not a rotation (|R^T R - I| >
/// kMaxRotationError or det R <= 0) or its t lies farther than kMaxTranslation from the camera (metres;
/// millimetres are the usual mistake). read_ycb_meta itself reads any numbers.
void check_meta_poses(const YcbMeta& meta, const std::filesystem::path& path);
inline constexpr double kMaxRotationError = 1e-3;
inline constexpr double kMaxTranslation = 20.0;

/// Storage class used for cls_indexes when writing (the real files' class is not documented; double is what
/// MATLAB writes by default).
enum class MetaClsType { f64, u8, i32 };

struct MetaWriteOptions {
  MetaClsType cls_type = MetaClsType::f64;
  /// zlib-compressed variables, as MATLAB's default v5 files.
  bool compress = true;
  /// The 116-byte text header. Empty: matio's default, which stamps the creation time (so two writes of the
  /// same meta differ); a fixed text makes the file a function of its contents (the synthetic generator).
  std::string header;
};

/// Writes a MATLAB v5 -meta.mat like YCB-Video's: cls_indexes (N,1), poses 3×4×N double (3×4 when N = 1,
/// as MATLAB saves it), factor_depth 1×1, intrinsic_matrix 3×3 (always written, from meta.K), center (N,2)
/// when it has N rows, rotation_translation_matrix 3×4 when set. Written atomically (temp file + rename).
/// Throws kg::Error when poses and cls_indexes differ in length or the file cannot be written.
void write_ycb_meta(const std::filesystem::path& path, const YcbMeta& meta, const MetaWriteOptions& opt = {});

}  // namespace kg::data

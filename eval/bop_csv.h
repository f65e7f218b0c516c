// BOP results CSV (`scene_id,im_id,obj_id,score,R,t,time`): strict reader with line-numbered errors, and
// writer. Format as bop_toolkit inout.load_bop_results / save_bop_results (reference/ecosystem.md §1.5).
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "eval/pose_metrics.h"

namespace kg::eval {

/// One row: the pose of object obj_id in image (scene_id, im_id). For YCB-Video roots, scene_id is the
/// sequence number (48 for data/0048), im_id the frame number (1 for 000001-*) and obj_id the class id 1..21.
struct BopEstimate {
  int scene_id = 0;
  int im_id = 0;
  int obj_id = 0;
  double score = 1.0;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();  // object→camera rotation (written row-wise)
  Eigen::Vector3d t_mm = Eigen::Vector3d::Zero();   // object→camera translation, millimetres
  double time = -1.0;  // seconds for the whole image (same on every row of the image); -1 = unknown
  int line = 0;        // 1-based line in the file it was read from; 0 if not read from a file
};

/// The pose in kgpose's units (metres): t = t_mm / 1000.
Pose to_pose(const BopEstimate& e);

struct BopReadOptions {
  /// obj_id must be in 1..max_obj_id (21 YCB-Video classes).
  int max_obj_id = 21;
  /// R must satisfy max |RᵀR − I|_ij <= rotation_tolerance and det R > 0. 1e-3 admits R printed with ~4
  /// significant digits and rejects anything that would move a 10 cm point by more than ~0.1 mm.
  double rotation_tolerance = 1e-3;
  /// All rows of an image must carry the same time within this many seconds (bop_toolkit checks to 1 ms).
  double time_tolerance = 1e-3;
  /// When set, rows whose image is not known (returns false) are errors; image_set_name names the set.
  std::function<bool(int scene_id, int im_id)> image_known;
  std::string image_set_name = "the dataset";
};

/// Parses CSV text. An optional header line `scene_id,im_id,obj_id,score,R,t,time` is accepted on line 1;
/// blank lines and a trailing '\r' are ignored. Throws kg::Error "<source>:<line>: ..." for: a column count
/// other than 7; a non-numeric or non-finite field (ids must be non-negative integers; R must have 9 and t 3
/// space-separated numbers); R not a rotation within rotation_tolerance; obj_id outside 1..max_obj_id; an
/// image image_known rejects; a time that is negative (other than -1) or differs from the image's earlier
/// rows.
std::vector<BopEstimate> parse_bop_csv(std::string_view text, std::string_view source,
                                       const BopReadOptions& options = {});

/// Reads a file with parse_bop_csv; throws kg::Error naming the file when it is missing or unreadable.
std::vector<BopEstimate> read_bop_csv(const std::filesystem::path& path, const BopReadOptions& options = {});

/// The CSV text with the header line. Numbers are written in the shortest form that reads back to the same
/// double, so write → read is exact.
std::string format_bop_csv(const std::vector<BopEstimate>& rows);

/// Writes format_bop_csv atomically (temp file + rename); throws kg::Error naming the file on failure.
void write_bop_csv(const std::filesystem::path& path, const std::vector<BopEstimate>& rows);

}  // namespace kg::eval

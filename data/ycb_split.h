// Frame identifiers, split lists (image_sets/*.txt and FFB6D's *_data_list.txt) and per-frame file paths.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

namespace kg::data {

/// One frame of the dataset: a real frame `data/SSSS/FFFFFF` (sequence >= 0) or a synthetic one
/// `data_syn/FFFFFF` (sequence = -1).
struct FrameId {
  int sequence = -1;
  int frame = 0;
  bool synthetic() const { return sequence < 0; }
  /// "data/0048/000001" or "data_syn/000001" (FFB6D list form; relative to the root).
  std::string rel() const;
  /// "0048/000001" (image_sets form) or "data_syn/000001".
  std::string short_name() const;
  /// ROOT/data/0048/000001 or ROOT/data_syn/000001: append "-color.png" etc.
  std::filesystem::path prefix(const std::filesystem::path& root) const;
  bool operator==(const FrameId& o) const { return sequence == o.sequence && frame == o.frame; }
  bool operator<(const FrameId& o) const {
    return sequence != o.sequence ? sequence < o.sequence : frame < o.frame;
  }
};

/// Parses "0048/000001", "data/0048/000001", "data_syn/000001" (also with a leading "./" or trailing
/// whitespace/CR). Throws kg::Error quoting the text otherwise.
FrameId parse_frame_id(const std::string& text);

/// Reads a split list (one id per line, either form; blank lines skipped, no trailing newline needed).
/// Throws kg::Error naming the file and line number when it is missing or a line does not parse.
std::vector<FrameId> read_split_list(const std::filesystem::path& path);

/// Writes ids one per line (atomic). `ffb6d_form` writes "data/0048/000001", otherwise "0048/000001".
void write_split_list(const std::filesystem::path& path, const std::vector<FrameId>& ids, bool ffb6d_form);

/// Resolves a split name against a root: "train"/"val"/"trainval"/"keyframe" → ROOT/image_sets/<name>.txt
/// when present; "train"/"test" → ROOT/train_data_list.txt / ROOT/test_data_list.txt (FFB6D) otherwise;
/// "keyframe" also tries ROOT/keyframe.txt, "test" also ROOT/image_sets/keyframe.txt; any other plain NAME
/// (no
/// '/', no extension) tries ROOT/image_sets/NAME.txt; failing that the string is taken as a path (relative to
/// ROOT if not absolute). Throws kg::Error listing the paths tried when none exists.
std::filesystem::path resolve_split(const std::filesystem::path& root, const std::string& split);

/// The files of one frame.
struct FramePaths {
  std::filesystem::path color, depth, label, meta, box;
};
FramePaths frame_paths(const std::filesystem::path& root, const FrameId& id);

/// One line of `-box.txt`: `<class_name> x1 y1 x2 y2` (pixels).
struct Box2d {
  int cls = 0;
  double x1 = 0, y1 = 0, x2 = 0, y2 = 0;
};
/// Reads -box.txt. Throws kg::Error naming the file and line on a missing file, unknown class or bad numbers.
std::vector<Box2d> read_box_file(const std::filesystem::path& path);
/// Writes -box.txt (atomic), class names from ycb_classes.
void write_box_file(const std::filesystem::path& path, const std::vector<Box2d>& boxes);

}  // namespace kg::data

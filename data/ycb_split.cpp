// Frame ids, split list files and -box.txt files.
#include "data/ycb_split.h"

#include <cstdio>
#include <sstream>

#include "core/check.h"
#include "data/atomic_file.h"
#include "data/ycb_classes.h"

namespace kg::data {

namespace fs = std::filesystem;

namespace {

bool all_digits(const std::string& s) {
  if (s.empty()) return false;
  for (char c : s)
    if (c < '0' || c > '9') return false;
  return true;
}

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return "";
  const auto e = s.find_last_not_of(" \t\r\n");
  return s.substr(b, e - b + 1);
}

std::string pad(int v, int width) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%0*d", width, v);
  return buf;
}

}  // namespace

std::string FrameId::rel() const {
  return synthetic() ? "data_syn/" + pad(frame, 6) : "data/" + pad(sequence, 4) + "/" + pad(frame, 6);
}
std::string FrameId::short_name() const {
  return synthetic() ? "data_syn/" + pad(frame, 6) : pad(sequence, 4) + "/" + pad(frame, 6);
}
fs::path FrameId::prefix(const fs::path& root) const { return root / rel(); }

FrameId parse_frame_id(const std::string& text) {
  std::string s = trim(text);
  if (s.rfind("./", 0) == 0) s = s.substr(2);
  std::vector<std::string> parts;
  std::stringstream ss(s);
  for (std::string p; std::getline(ss, p, '/');) parts.push_back(p);
  FrameId id;
  auto bad = [&]() {
    KG_FAIL("bad frame id \"", text.size() > 80 ? text.substr(0, 60) + "..." : text,
            "\": expected SSSS/FFFFFF, data/SSSS/FFFFFF or data_syn/FFFFFF");
  };
  // At most 9 digits each (std::stoi would throw a bare "stoi" beyond int's range).
  auto number = [&](const std::string& digits) {
    if (digits.size() > 9) {
      KG_FAIL("bad frame id \"", text.size() > 80 ? text.substr(0, 60) + "..." : text, "\": the number ",
              digits, " has ", digits.size(), " digits, at most 9 (expected SSSS/FFFFFF)");
    }
    return std::stoi(digits);
  };
  if (parts.size() == 2 && parts[0] == "data_syn" && all_digits(parts[1])) {
    id.sequence = -1;
    id.frame = number(parts[1]);
  } else if (parts.size() == 2 && all_digits(parts[0]) && all_digits(parts[1])) {
    id.sequence = number(parts[0]);
    id.frame = number(parts[1]);
  } else if (parts.size() == 3 && parts[0] == "data" && all_digits(parts[1]) && all_digits(parts[2])) {
    id.sequence = number(parts[1]);
    id.frame = number(parts[2]);
  } else {
    bad();
  }
  return id;
}

std::vector<FrameId> read_split_list(const fs::path& path) {
  KG_CHECK(fs::exists(path), "missing split list ", path);
  std::istringstream in(read_text_file(path));
  std::vector<FrameId> ids;
  int lineno = 0;
  for (std::string line; std::getline(in, line);) {
    ++lineno;
    // A UTF-8 byte-order mark (an editor's or a spreadsheet's) before the first id.
    if (lineno == 1 && line.rfind("\xEF\xBB\xBF", 0) == 0) line = line.substr(3);
    if (trim(line).empty()) continue;
    try {
      ids.push_back(parse_frame_id(line));
    } catch (const std::exception& e) {
      KG_FAIL(path.string(), ":", lineno, ": ", e.what());
    }
  }
  return ids;
}

void write_split_list(const fs::path& path, const std::vector<FrameId>& ids, bool ffb6d_form) {
  std::string out;
  for (const auto& id : ids) out += (ffb6d_form ? id.rel() : id.short_name()) + "\n";
  write_text_atomically(path, out);
}

fs::path resolve_split(const fs::path& root, const std::string& split) {
  std::vector<fs::path> tried;
  auto try_path = [&](const fs::path& p) {
    tried.push_back(p);
    return fs::exists(p);
  };
  if (split == "train" || split == "val" || split == "trainval" || split == "keyframe") {
    if (try_path(root / "image_sets" / (split + ".txt"))) return tried.back();
  }
  if (split == "train" && try_path(root / "train_data_list.txt")) return tried.back();
  if ((split == "test" || split == "keyframe") && try_path(root / "test_data_list.txt")) return tried.back();
  if (split == "keyframe" && try_path(root / "keyframe.txt")) return tried.back();
  // Any other plain name is a list of the dataset's own: image_sets/NAME.txt.
  if (!split.empty() && split.find('/') == std::string::npos && fs::path(split).extension().empty() &&
      try_path(root / "image_sets" / (split + ".txt")))
    return tried.back();
  // The original dataset's test set is its keyframe list.
  if (split == "test" && try_path(root / "image_sets" / "keyframe.txt")) return tried.back();
  {
    fs::path p(split);
    if (!p.is_absolute()) p = root / p;
    if (try_path(p)) return p;
  }
  std::string list;
  for (const auto& p : tried) list += " " + p.string();
  KG_FAIL("split \"", split, "\" not found; tried:", list);
}

FramePaths frame_paths(const fs::path& root, const FrameId& id) {
  const std::string p = id.prefix(root).string();
  return {p + "-color.png", p + "-depth.png", p + "-label.png", p + "-meta.mat", p + "-box.txt"};
}

std::vector<Box2d> read_box_file(const fs::path& path) {
  KG_CHECK(fs::exists(path), "missing box file ", path);
  std::istringstream in(read_text_file(path));
  std::vector<Box2d> boxes;
  int lineno = 0;
  for (std::string line; std::getline(in, line);) {
    ++lineno;
    if (trim(line).empty()) continue;
    std::istringstream ls(line);
    std::string name;
    Box2d b;
    KG_CHECK(static_cast<bool>(ls >> name >> b.x1 >> b.y1 >> b.x2 >> b.y2), path.string(), ":", lineno,
             ": expected \"<class_name> x1 y1 x2 y2\", got \"", trim(line), "\"");
    b.cls = ycb_class_id(name);
    KG_CHECK(b.cls > 0, path.string(), ":", lineno, ": unknown class name \"", name, "\"");
    boxes.push_back(b);
  }
  return boxes;
}

void write_box_file(const fs::path& path, const std::vector<Box2d>& boxes) {
  std::string out;
  char buf[160];
  for (const auto& b : boxes) {
    std::snprintf(buf, sizeof buf, "%s %.2f %.2f %.2f %.2f\n", std::string(ycb_class_name(b.cls)).c_str(),
                  b.x1, b.y1, b.x2, b.y2);
    out += buf;
  }
  write_text_atomically(path, out);
}

}  // namespace kg::data

// BOP results CSV reader (strict, line-numbered errors) and writer (shortest round-trip numbers, atomic).
#include "eval/bop_csv.h"

#include <charconv>
#include <cmath>
#include <map>
#include <utility>

#include <Eigen/Dense>

#include "core/check.h"
#include "data/atomic_file.h"

namespace kg::eval {

namespace {

constexpr std::string_view kHeader = "scene_id,im_id,obj_id,score,R,t,time";
constexpr std::string_view kColumns[7] = {"scene_id", "im_id", "obj_id", "score", "R", "t", "time"};

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) s.remove_suffix(1);
  return s;
}

// User text quoted in an error, cut to a readable length (a 6 MB line must not give a 6 MB message).
std::string clip(std::string_view s) {
  constexpr size_t kShown = 60;
  if (s.size() <= kShown + 20) return std::string(s);
  return std::string(s.substr(0, kShown)) + "... (" + std::to_string(s.size()) + " characters)";
}

std::vector<std::string_view> split(std::string_view s, char sep) {
  std::vector<std::string_view> out;
  size_t start = 0;
  while (true) {
    const size_t pos = s.find(sep, start);
    if (pos == std::string_view::npos) {
      out.push_back(s.substr(start));
      return out;
    }
    out.push_back(s.substr(start, pos - start));
    start = pos + 1;
  }
}

std::vector<std::string_view> split_spaces(std::string_view s) {
  std::vector<std::string_view> out;
  size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && (s[i] == ' ' || s[i] == '\t')) ++i;
    size_t j = i;
    while (j < s.size() && s[j] != ' ' && s[j] != '\t') ++j;
    if (j > i) out.push_back(s.substr(i, j - i));
    i = j;
  }
  return out;
}

// Context for messages: "<source>:<line>: field <name>".
struct Where {
  std::string_view source;
  int line;
};

double parse_double(std::string_view s, const Where& w, std::string_view field) {
  std::string_view v = trim(s);
  if (!v.empty() && v.front() == '+') v.remove_prefix(1);
  double x = 0;
  const auto [ptr, ec] = std::from_chars(v.data(), v.data() + v.size(), x);
  KG_CHECK(!v.empty() && ec == std::errc() && ptr == v.data() + v.size(), w.source, ":", w.line, ": field ",
           field, ": '", clip(s), "' is not a number");
  KG_CHECK(std::isfinite(x), w.source, ":", w.line, ": field ", field, ": '", clip(s),
           "' is not a finite number");
  return x;
}

int parse_id(std::string_view s, const Where& w, std::string_view field) {
  const std::string_view v = trim(s);
  int x = 0;
  const auto [ptr, ec] = std::from_chars(v.data(), v.data() + v.size(), x);
  KG_CHECK(!v.empty() && ec == std::errc() && ptr == v.data() + v.size() && x >= 0, w.source, ":", w.line,
           ": field ", field, ": '", clip(s), "' is not a non-negative integer");
  return x;
}

void parse_vector(std::string_view s, const Where& w, std::string_view field, size_t n, double* out) {
  const std::vector<std::string_view> parts = split_spaces(trim(s));
  KG_CHECK(parts.size() == n, w.source, ":", w.line, ": field ", field, ": expected ", n,
           " space-separated numbers, got ", parts.size(), " ('", clip(trim(s)), "')");
  for (size_t i = 0; i < n; ++i) out[i] = parse_double(parts[i], w, field);
}

bool is_header(std::string_view line) {
  const std::vector<std::string_view> f = split(line, ',');
  return !f.empty() && trim(f[0]) == "scene_id";
}

void append_number(std::string& out, double x) {
  char buf[64];
  const auto [ptr, ec] = std::to_chars(buf, buf + sizeof(buf), x);
  KG_CHECK(ec == std::errc(), "format_bop_csv: cannot format ", x);
  out.append(buf, ptr);
}

}  // namespace

Pose to_pose(const BopEstimate& e) {
  Pose p;
  p.R = e.R;
  p.t = e.t_mm / 1000.0;
  return p;
}

std::vector<BopEstimate> parse_bop_csv(std::string_view text, std::string_view source,
                                       const BopReadOptions& options) {
  std::vector<BopEstimate> rows;
  // First line and time of each image, for the one-time-per-image rule.
  std::map<std::pair<int, int>, std::pair<int, double>> image_time;
  int line_no = 0;
  size_t pos = 0;
  // A UTF-8 byte-order mark (spreadsheet exports) is not part of the first column's name.
  if (text.substr(0, 3) == "\xEF\xBB\xBF") pos = 3;
  while (pos <= text.size()) {
    size_t end = text.find('\n', pos);
    if (end == std::string_view::npos) end = text.size();
    const std::string_view raw = text.substr(pos, end - pos);
    pos = end + 1;
    ++line_no;
    const std::string_view line = trim(raw);
    if (line.empty()) {
      if (end == text.size()) break;
      continue;
    }
    const Where w{source, line_no};
    if (rows.empty() && line_no == 1 && is_header(line)) {
      const std::vector<std::string_view> f = split(line, ',');
      KG_CHECK(f.size() == 7, source, ":1: header has ", f.size(), " columns, expected 7: ", kHeader);
      for (size_t i = 0; i < 7; ++i) {
        KG_CHECK(trim(f[i]) == kColumns[i], source, ":1: header column ", i + 1, " is '", clip(trim(f[i])),
                 "', expected '", kColumns[i], "' (", kHeader, ")");
      }
      continue;
    }
    const std::vector<std::string_view> f = split(line, ',');
    KG_CHECK(f.size() == 7, source, ":", line_no, ": expected 7 comma-separated columns (", kHeader,
             "), got ", f.size());
    BopEstimate e;
    e.line = line_no;
    e.scene_id = parse_id(f[0], w, "scene_id");
    e.im_id = parse_id(f[1], w, "im_id");
    e.obj_id = parse_id(f[2], w, "obj_id");
    e.score = parse_double(f[3], w, "score");
    double r[9];
    parse_vector(f[4], w, "R", 9, r);
    e.R << r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8];  // row-wise
    parse_vector(f[5], w, "t", 3, e.t_mm.data());
    e.time = parse_double(f[6], w, "time");

    KG_CHECK(e.obj_id >= 1 && e.obj_id <= options.max_obj_id, source, ":", line_no, ": unknown obj_id ",
             e.obj_id, " (expected 1..", options.max_obj_id, ")");
    const double ortho = (e.R.transpose() * e.R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
    const double det = e.R.determinant();
    KG_CHECK(ortho <= options.rotation_tolerance && det > 0, source, ":", line_no,
             ": R is not a rotation matrix: max |R^T R - I| = ", ortho, ", det R = ", det, " (tolerance ",
             options.rotation_tolerance, ", det must be > 0)");
    if (options.image_known) {
      KG_CHECK(options.image_known(e.scene_id, e.im_id), source, ":", line_no, ": image scene_id ",
               e.scene_id, " im_id ", e.im_id, " is not in ", options.image_set_name);
    }
    KG_CHECK(e.time >= 0 || e.time == -1.0, source, ":", line_no, ": time ", e.time,
             " is negative (seconds per image, or -1 when unknown)");
    const auto key = std::make_pair(e.scene_id, e.im_id);
    const auto [it, inserted] = image_time.try_emplace(key, line_no, e.time);
    if (!inserted) {
      const auto [first_line, first_time] = it->second;
      KG_CHECK(std::abs(e.time - first_time) <= options.time_tolerance, source, ":", line_no,
               ": inconsistent time for image scene_id ", e.scene_id, " im_id ", e.im_id, ": ", e.time,
               " s here but ", first_time, " s on line ", first_line,
               " (BOP requires one time per image, tolerance ", options.time_tolerance, " s)");
    }
    rows.push_back(e);
    if (end == text.size()) break;
  }
  return rows;
}

std::vector<BopEstimate> read_bop_csv(const std::filesystem::path& path, const BopReadOptions& options) {
  const std::string text = data::read_text_file(path);
  return parse_bop_csv(text, path.string(), options);
}

std::string format_bop_csv(const std::vector<BopEstimate>& rows) {
  std::string out(kHeader);
  out += '\n';
  for (const BopEstimate& e : rows) {
    out += std::to_string(e.scene_id) + ',' + std::to_string(e.im_id) + ',' + std::to_string(e.obj_id) + ',';
    append_number(out, e.score);
    out += ',';
    for (int i = 0; i < 9; ++i) {
      if (i) out += ' ';
      append_number(out, e.R(i / 3, i % 3));
    }
    out += ',';
    for (int i = 0; i < 3; ++i) {
      if (i) out += ' ';
      append_number(out, e.t_mm(i));
    }
    out += ',';
    append_number(out, e.time);
    out += '\n';
  }
  return out;
}

void write_bop_csv(const std::filesystem::path& path, const std::vector<BopEstimate>& rows) {
  data::write_text_atomically(path, format_bop_csv(rows));
}

}  // namespace kg::eval

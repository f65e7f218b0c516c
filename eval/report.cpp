// Terminal table, JSON and CSV reports, and the accuracy–threshold curve plot (OpenCV drawing).
#include "eval/report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "core/check.h"
#include "data/atomic_file.h"
#include "data/image_io.h"
#include "data/ycb_classes.h"
#include "eval/shape_symmetry.h"

namespace kg::eval {

namespace {

std::string symmetric_ids_text(SymmetricSet set) {
  return set == SymmetricSet::ycb ? "{13,16,19,20,21}" : "{1,13,14,16,18,19,20,21}";
}

// A diagnostic for the tables: "-" where there is none (no found instance, a symmetric class).
std::string number_text(double v, int decimals) {
  if (!std::isfinite(v)) return "-";
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.*f", decimals, v);
  return buf;
}

std::string row_text(const std::string& label, const std::string& count, const MetricRow& m,
                     const PoseErrorStats* e) {
  char buf[200];
  std::snprintf(buf, sizeof(buf), "%-34s %8s  %7.2f  %7.2f  %9.2f  %6s  %6s\n", label.c_str(), count.c_str(),
                m.adds_auc, m.addsym_auc, m.adds_2cm, e ? number_text(e->median_t_cm, 2).c_str() : "-",
                e ? number_text(e->median_r_deg, 1).c_str() : "-");
  return buf;
}

// Diagnostics, not protocol metrics; null where there is no instance to take them over.
nlohmann::ordered_json number(double v) {
  return std::isfinite(v) ? nlohmann::ordered_json(v) : nlohmann::ordered_json();
}

std::string orientation_row(const std::string& label, const OrientationStats& o, const KeypointOffsetStats& k,
                            double seg_iou_pct, const std::string& symmetry) {
  const std::string tail = symmetry.empty() ? "" : "  " + symmetry;
  char buf[256];
  std::snprintf(buf, sizeof(buf), "%-34s %7s  %7s  %7s  %6s  %7s  %9s  %7s%s\n", label.c_str(),
                number_text(o.pred_yaw_spread_deg, 1).c_str(), number_text(o.true_yaw_spread_deg, 1).c_str(),
                number_text(o.median_yaw_err_deg, 1).c_str(), number_text(o.median_r_full_deg, 1).c_str(),
                number_text(o.median_r_shape_deg, 1).c_str(),
                number_text(k.mean_over_keypoints_cm(), 2).c_str(), number_text(seg_iou_pct, 1).c_str(),
                tail.c_str());
  return buf;
}

// The second table: does the model learn orientation (OrientationStats) and how far off are its keypoint
// offsets (KeypointOffsetStats).
std::string orientation_table(const EvalSummary& s) {
  std::ostringstream os;
  char head[256];
  std::snprintf(head, sizeof(head), "%-34s %7s  %7s  %7s  %6s  %7s  %9s  %7s  %s\n", "object", "yaw sd",
                "true sd", "yaw err", "R full", "R shape", "kp off cm", "seg IoU", "bare-shape symmetry");
  const std::string rule(119, '-');
  os << "\norientation diagnostics of the found instances (degrees) and keypoint offset errors (not protocol "
     << "metrics):\n"
     << head << rule << "\n";
  for (const ClassRow& c : s.classes) {
    const std::string label = (is_symmetric(c.id, s.symmetric) ? "*" : " ") + c.name;
    os << orientation_row(label, c.orientation, c.kp_offsets, c.segmentation.iou_pct,
                          shape_symmetry(c.id).description);
  }
  os << rule << "\n"
     << orientation_row("ALL (yaw sd: mean of " + std::to_string(s.orientation.yaw_classes) + " classes)",
                        s.orientation, s.kp_offsets, s.segmentation.mean_iou_pct(), "")
     << "yaw sd / true sd: circular standard deviation of the predicted / true yaw about the true z axis "
        "(the "
     << "table normal); a model stuck at one rotation has yaw sd far below true sd. yaw err: median "
        "|predicted - "
     << "true| yaw.\n"
     << "R full / R shape: median rotation error, full and modulo the bare shape's symmetry. kp off cm: mean "
     << "|predicted - true keypoint offset| over the keypoints and the class's labelled points (network "
     << "evaluations only). seg IoU: % intersection over union of the class's sampled points and those the "
     << "network labels as it (ALL: the mean over the classes).\n"
     << "ALL: the spreads are averaged over the classes whose shape fixes the yaw (not the cans and the "
        "bowl), "
     << "the medians pool the instances.\n";
  auto segmentation_line = [&](const std::string& what, const SegmentationStats& g) {
    if (g.empty()) return;
    os << what << ": " << number_text(g.accuracy_pct(), 1)
       << " % labelled right, mean IoU of the object classes " << number_text(g.mean_iou_pct(), 1)
       << " %, background IoU " << number_text(g.iou_pct(0), 1) << " %\n";
  };
  segmentation_line("segmentation of the " + std::to_string(s.segmentation.points()) + " sampled points",
                    s.segmentation);
  segmentation_line(
      "pixel head's segmentation of all " + std::to_string(s.pixel_segmentation.points()) + " pixels",
      s.pixel_segmentation);
  return os.str();
}

nlohmann::ordered_json errors_json(const PoseErrorStats& e) {
  return {{"found", e.found},
          {"median_t_cm", number(e.median_t_cm)},
          {"p90_t_cm", number(e.p90_t_cm)},
          {"asymmetric_found", e.asymmetric_found},
          {"median_r_deg", number(e.median_r_deg)},
          {"p90_r_deg", number(e.p90_r_deg)}};
}

nlohmann::ordered_json orientation_json(const OrientationStats& o) {
  return {{"yaw_found", o.yaw_found},
          {"pred_yaw_spread_deg", number(o.pred_yaw_spread_deg)},
          {"true_yaw_spread_deg", number(o.true_yaw_spread_deg)},
          {"median_yaw_err_deg", number(o.median_yaw_err_deg)},
          {"rotation_found", o.rotation_found},
          {"median_r_full_deg", number(o.median_r_full_deg)},
          {"median_r_shape_deg", number(o.median_r_shape_deg)}};
}

nlohmann::ordered_json pooled_orientation_json(const OrientationStats& o) {
  nlohmann::ordered_json j = {{"yaw_classes", o.yaw_classes}};
  j.update(orientation_json(o));
  return j;
}

// null when the evaluation had no network outputs (BOP CSV input) or the class no labelled point.
nlohmann::ordered_json kp_offsets_json(const KeypointOffsetStats& k) {
  if (k.empty()) return nullptr;
  return {{"points", k.points}, {"mean_cm", k.mean_over_keypoints_cm()}, {"per_keypoint_cm", k.mean_cm()}};
}

// null when the evaluation had no network outputs (BOP CSV input).
nlohmann::ordered_json segmentation_json(const SegmentationRow& r) {
  if (r.points == 0 && !std::isfinite(r.precision_pct)) return nullptr;
  return {{"points", r.points},
          {"iou_pct", number(r.iou_pct)},
          {"recall_pct", number(r.recall_pct)},
          {"precision_pct", number(r.precision_pct)}};
}

nlohmann::ordered_json segmentation_json(const SegmentationStats& g) {
  if (g.empty()) return nullptr;
  return {{"points", g.points()},
          {"accuracy_pct", number(g.accuracy_pct())},
          {"mean_iou_pct", number(g.mean_iou_pct())},
          {"background_iou_pct", number(g.iou_pct(0))}};
}

// A class's orientation, keypoint-offset and segmentation diagnostics, with the class's shape symmetry.
nlohmann::ordered_json class_diagnostics(const ClassRow& c) {
  nlohmann::ordered_json o = {{"shape_symmetry", shape_symmetry(c.id).description},
                              {"shape_fixes_yaw", shape_fixes_yaw(c.id)}};
  o.update(orientation_json(c.orientation));
  return {{"orientation", o},
          {"kp_offsets", kp_offsets_json(c.kp_offsets)},
          {"segmentation", segmentation_json(c.segmentation)}};
}

nlohmann::ordered_json class_head(const ClassRow& c) {
  return {{"id", c.id}, {"name", c.name}, {"instances", c.instances}};
}

nlohmann::ordered_json metrics_json(const MetricRow& m) {
  return {{"add_auc", m.add_auc},
          {"adds_auc", m.adds_auc},
          {"addsym_auc", m.addsym_auc},
          {"adds_2cm", m.adds_2cm}};
}

std::string fixed4(double x) {
  char buf[48];
  std::snprintf(buf, sizeof(buf), "%.4f", x);
  return buf;
}

}  // namespace

std::string format_table(const EvalSummary& s) {
  std::ostringstream os;
  os << "AUC of accuracy vs. distance threshold, 0 to 0.1 m (VOCap, YCB-Video toolbox), in %; "
     << "symmetric set: " << symmetric_set_name(s.symmetric) << " " << symmetric_ids_text(s.symmetric)
     << "\n";
  char head[200];
  std::snprintf(head, sizeof(head), "%-34s %8s  %7s  %7s  %9s  %6s  %6s\n", "object", "inst.", "ADD-S",
                "ADD(S)", "ADD-S<2cm", "t cm", "R deg");
  const std::string rule(90, '-');
  os << head << rule << "\n";
  for (const ClassRow& c : s.classes) {
    const std::string label = (is_symmetric(c.id, s.symmetric) ? "*" : " ") + c.name;
    os << row_text(label, std::to_string(c.instances), c.metrics, &c.errors);
  }
  os << rule << "\n";
  os << row_text("MEAN of " + std::to_string(s.classes.size()) + " classes (per-class avg)", "-", s.mean,
                 nullptr);
  os << row_text("ALL instances pooled", std::to_string(s.instances), s.all, &s.errors);
  os << "* symmetric: ADD(S) uses ADD-S for these classes, ADD for the others.\n"
     << "t cm / R deg: median translation error and rotation-angle error of the found instances "
        "(diagnostics, "
     << "not protocol metrics; no rotation for symmetric classes).\n"
     << "MEAN = average of the per-class numbers above (FFB6D's \"Average of all object\"); "
     << "ALL = every instance pooled into one curve (the \"ALL\" of the PoseCNN/FFB6D tables).\n";
  if (s.missed > 0) {
    os << "missed objects (no prediction): " << s.missed << " of " << s.instances
       << " instances, counted as failures (distance = infinity).\n";
  }
  if (s.errors.found > 0) {
    char line[256];
    std::snprintf(line, sizeof(line),
                  "pose errors of the %lld found instances: translation median %.2f cm, 90%% %.2f cm",
                  static_cast<long long>(s.errors.found), s.errors.median_t_cm, s.errors.p90_t_cm);
    os << line;
    if (s.errors.asymmetric_found > 0) {
      std::snprintf(line, sizeof(line), "; rotation (%lld asymmetric) median %.1f deg, 90%% %.1f deg",
                    static_cast<long long>(s.errors.asymmetric_found), s.errors.median_r_deg,
                    s.errors.p90_r_deg);
      os << line;
    }
    os << "\n";
  }
  os << orientation_table(s);
  return os.str();
}

nlohmann::ordered_json report_json(const EvalSummary& s) {
  nlohmann::ordered_json classes = nlohmann::ordered_json::array();
  for (const ClassRow& c : s.classes) {
    nlohmann::ordered_json j = class_head(c);
    j.update(metrics_json(c.metrics));
    j["errors"] = errors_json(c.errors);
    j.update(class_diagnostics(c));
    classes.push_back(std::move(j));
  }
  nlohmann::ordered_json protocol = {
      {"mean", "mean of the per-class values over the classes present"},
      {"all", "all instances pooled into one accuracy-threshold curve (the tables' ALL)"},
      {"auc", "VOCap area under accuracy vs. threshold, 0 to 0.1 m, percent"},
      {"adds_2cm", "percent of instances with ADD-S < 0.02 m"},
      {"symmetric_set", std::string(symmetric_set_name(s.symmetric))},
      {"symmetric_ids", s.symmetric == SymmetricSet::ycb ? std::vector<int>{13, 16, 19, 20, 21}
                                                         : std::vector<int>{1, 13, 14, 16, 18, 19, 20, 21}},
      {"instances", s.instances},
      {"missed", s.missed}};
  return {{"classes", classes},
          {"mean", metrics_json(s.mean)},
          {"all", metrics_json(s.all)},
          {"errors", errors_json(s.errors)},
          {"orientation", pooled_orientation_json(s.orientation)},
          {"kp_offsets", kp_offsets_json(s.kp_offsets)},
          {"segmentation", segmentation_json(s.segmentation)},
          {"pixel_segmentation", segmentation_json(s.pixel_segmentation)},
          {"protocol", protocol}};
}

nlohmann::ordered_json class_diagnostics_json(const EvalSummary& s) {
  nlohmann::ordered_json out = nlohmann::ordered_json::array();
  for (const ClassRow& c : s.classes) {
    nlohmann::ordered_json j = class_head(c);
    j.update(class_diagnostics(c));
    out.push_back(std::move(j));
  }
  return out;
}

void write_json_report(const std::filesystem::path& path, const EvalSummary& s) {
  data::write_text_atomically(path, report_json(s).dump(2) + "\n");
}

std::string format_report_csv(const EvalSummary& s) {
  std::string out = "row,id,name,instances,add_auc,adds_auc,addsym_auc,adds_2cm\n";
  auto line = [&](const std::string& row, const std::string& id, const std::string& name, int64_t n,
                  const MetricRow& m) {
    out += row + ',' + id + ',' + name + ',' + std::to_string(n) + ',' + fixed4(m.add_auc) + ',' +
           fixed4(m.adds_auc) + ',' + fixed4(m.addsym_auc) + ',' + fixed4(m.adds_2cm) + '\n';
  };
  for (const ClassRow& c : s.classes) line("class", std::to_string(c.id), c.name, c.instances, c.metrics);
  line("mean", "", "mean of classes", s.instances, s.mean);
  line("all", "", "all instances pooled", s.instances, s.all);
  return out;
}

void write_csv_report(const std::filesystem::path& path, const EvalSummary& s) {
  data::write_text_atomically(path, format_report_csv(s));
}

double accuracy_at(const std::vector<double>& sorted_distances, double threshold) {
  if (sorted_distances.empty()) return 0.0;
  const auto it = std::upper_bound(sorted_distances.begin(), sorted_distances.end(), threshold);
  return 100.0 * static_cast<double>(it - sorted_distances.begin()) /
         static_cast<double>(sorted_distances.size());
}

cv::Mat render_curves(const std::vector<InstanceScore>& scores, SymmetricSet set, int width, int height,
                      const std::string& title) {
  KG_CHECK(width >= 320 && height >= 240, "render_curves: image must be at least 320x240, got ", width, "x",
           height);
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  const int left = 70, right = 20, top = 50, bottom = 60;
  const int pw = width - left - right, ph = height - top - bottom;
  auto px = [&](double metres) { return left + static_cast<int>(std::lround(metres / 0.1 * pw)); };
  auto py = [&](double percent) { return top + ph - static_cast<int>(std::lround(percent / 100.0 * ph)); };
  const cv::Scalar black(0, 0, 0), grid(225, 225, 225);
  const int font = cv::FONT_HERSHEY_SIMPLEX;
  for (int cm = 0; cm <= 10; ++cm) {
    const int x = px(cm / 100.0);
    cv::line(img, {x, top}, {x, top + ph}, grid, 1);
    cv::line(img, {x, top + ph}, {x, top + ph + 5}, black, 1);
    const std::string t = std::to_string(cm);
    cv::putText(img, t, {x - 4 * static_cast<int>(t.size()), top + ph + 20}, font, 0.45, black, 1,
                cv::LINE_AA);
  }
  for (int p = 0; p <= 100; p += 10) {
    const int y = py(p);
    cv::line(img, {left, y}, {left + pw, y}, grid, 1);
    cv::line(img, {left - 5, y}, {left, y}, black, 1);
    const std::string t = std::to_string(p);
    cv::putText(img, t, {left - 12 - 8 * static_cast<int>(t.size()), y + 5}, font, 0.45, black, 1,
                cv::LINE_AA);
  }
  cv::rectangle(img, {left, top}, {left + pw, top + ph}, black, 1);
  cv::putText(img, "distance threshold (cm)", {left + pw / 2 - 95, height - 15}, font, 0.5, black, 1,
              cv::LINE_AA);
  cv::putText(img, "accuracy (%)", {8, top - 12}, font, 0.5, black, 1, cv::LINE_AA);
  const std::string heading =
      title.empty() ? "ALL: " + std::to_string(scores.size()) + " instances pooled" : title;
  const cv::Size heading_size = cv::getTextSize(heading, font, 0.55, 1, nullptr);
  cv::putText(img, heading, {std::max(4, (width - heading_size.width) / 2), 22}, font, 0.55, black, 1,
              cv::LINE_AA);

  std::vector<double> adds, addsym;
  for (const InstanceScore& s : scores) {
    adds.push_back(s.adds);
    addsym.push_back(addsym_distance(s, set));
  }
  const double auc_adds = pose_auc(adds), auc_addsym = pose_auc(addsym);
  std::sort(adds.begin(), adds.end());
  std::sort(addsym.begin(), addsym.end());
  struct Curve {
    const std::vector<double>* d;
    cv::Scalar colour;  // RGB
    std::string label;
  };
  char l1[64], l2[64];
  std::snprintf(l1, sizeof(l1), "ADD-S   AUC %.2f", auc_adds);
  std::snprintf(l2, sizeof(l2), "ADD(S)  AUC %.2f", auc_addsym);
  const Curve curves[2] = {{&adds, cv::Scalar(31, 119, 180), l1}, {&addsym, cv::Scalar(214, 39, 40), l2}};
  for (int c = 0; c < 2; ++c) {
    // One vertex per pixel column: the step curve at the plot's resolution.
    std::vector<cv::Point> pts;
    for (int i = 0; i <= pw; ++i) {
      const double th = 0.1 * i / pw;
      pts.emplace_back(left + i, py(accuracy_at(*curves[c].d, th)));
    }
    cv::polylines(img, pts, false, curves[c].colour, 2, cv::LINE_AA);
    const int ly = top + ph - 50 + 22 * c;
    cv::line(img, {left + pw - 190, ly - 4}, {left + pw - 160, ly - 4}, curves[c].colour, 2, cv::LINE_AA);
    cv::putText(img, curves[c].label, {left + pw - 150, ly}, font, 0.45, black, 1, cv::LINE_AA);
  }
  return img;
}

void write_curves_png(const std::filesystem::path& path, const std::vector<InstanceScore>& scores,
                      SymmetricSet set, int width, int height) {
  data::write_color_png(path, render_curves(scores, set, width, height));
}

cv::Mat render_class_curves(const std::vector<InstanceScore>& scores, SymmetricSet set, int columns) {
  KG_CHECK(!scores.empty(), "render_class_curves: no instance scored");
  std::map<int, std::vector<InstanceScore>> by_class;
  for (const InstanceScore& s : scores) by_class[s.class_id].push_back(s);
  std::vector<cv::Mat> panels;
  for (const auto& [id, list] : by_class) {
    const std::string name = (is_symmetric(id, set) ? "*" : "") + std::string(data::ycb_class_name(id)) +
                             ": " + std::to_string(list.size()) +
                             (list.size() == 1 ? " instance" : " instances");
    panels.push_back(render_curves(list, set, 400, 300, name));
  }
  const int cols = std::max(1, std::min(columns, static_cast<int>(panels.size())));
  const int rows = (static_cast<int>(panels.size()) + cols - 1) / cols;
  cv::Mat sheet(rows * 300, cols * 400, CV_8UC3, cv::Scalar(255, 255, 255));
  for (size_t i = 0; i < panels.size(); ++i)
    panels[i].copyTo(
        sheet(cv::Rect(static_cast<int>(i % cols) * 400, static_cast<int>(i / cols) * 300, 400, 300)));
  return sheet;
}

void write_class_curves_png(const std::filesystem::path& path, const std::vector<InstanceScore>& scores,
                            SymmetricSet set) {
  data::write_color_png(path, render_class_curves(scores, set));
}

}  // namespace kg::eval

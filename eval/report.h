// Reports of an evaluation: the paper's table on the terminal, JSON, CSV, and the accuracy–threshold curve
// PNG. Per-frame overlay images are in eval/overlay.h.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core/mat.hpp>

#include "eval/pose_metrics.h"

namespace kg::eval {

/// The table in the layout of the paper's (object | ADD-S | ADD(S) | ADD-S<2cm, AUCs with the 0.1 m cap, in
/// %), one row per class (symmetric classes of the chosen set marked '*'), then the MEAN row (mean of the
/// per-class values) and the ALL row (pooled over all instances), each labelled with what it is, and a
/// legend; then a second table of the orientation and keypoint-offset diagnostics per class and ALL, with its
/// legend.
std::string format_table(const EvalSummary& s);

/// {"classes": [{"id", "name", "instances", "add_auc", "adds_auc", "addsym_auc", "adds_2cm", "errors",
///               "orientation", "kp_offsets"}, ...],
///  "mean": {four metrics}, "all": {four metrics}, "errors", "orientation", "kp_offsets", "protocol": {...}}
/// (keys in this order); metrics in percent. "protocol" says what mean/all are, the symmetric set, the AUC
/// cap and the instance/miss counts. The diagnostics (not protocol metrics; null where there is no instance):
///  - "errors": PoseErrorStats (median / 90 % translation in cm and rotation in degrees);
///  - "orientation": OrientationStats, degrees: yaw_found, pred_yaw_spread_deg, true_yaw_spread_deg,
///    median_yaw_err_deg, rotation_found, median_r_full_deg, median_r_shape_deg; per class also
///    "shape_symmetry" (ShapeSymmetry::description) and "shape_fixes_yaw"; at the top also "yaw_classes";
///  - "kp_offsets": KeypointOffsetStats as {"points", "mean_cm" (over keypoints), "per_keypoint_cm": [K]}, or
///    null (scored from a CSV, or no labelled point).
nlohmann::ordered_json report_json(const EvalSummary& s);

/// The per-class diagnostics alone, [{"id", "name", "instances", "orientation", "kp_offsets"}, ...] as in
/// report_json (the trainer's validation records carry them).
nlohmann::ordered_json class_diagnostics_json(const EvalSummary& s);

/// report_json written with 2-space indent, atomically.
void write_json_report(const std::filesystem::path& path, const EvalSummary& s);

/// CSV with header `row,id,name,instances,add_auc,adds_auc,addsym_auc,adds_2cm`: row = "class" per class,
/// then "mean" (mean of classes; instances = total) and "all" (pooled). Percent, 4 decimals.
std::string format_report_csv(const EvalSummary& s);
void write_csv_report(const std::filesystem::path& path, const EvalSummary& s);

/// The accuracy–threshold plot: % of instances with distance <= threshold against the threshold over 0–10 cm,
/// the ADD-S and ADD(S) curves of all instances pooled (ALL), axes labelled, AUCs in the legend, `title`
/// above (empty: "ALL: N instances pooled"). Written as a PNG (OpenCV drawing, atomic). Throws kg::Error
/// naming the file on failure.
cv::Mat render_curves(const std::vector<InstanceScore>& scores, SymmetricSet set, int width = 800,
                      int height = 560, const std::string& title = "");  // CV_8UC3, RGB
void write_curves_png(const std::filesystem::path& path, const std::vector<InstanceScore>& scores,
                      SymmetricSet set, int width = 800, int height = 560);

/// One figure of every class's curves: a render_curves panel per class (its name, '*' when symmetric, and its
/// instance count as the title), `columns` a row, in class-id order. Throws kg::Error when scores is empty.
cv::Mat render_class_curves(const std::vector<InstanceScore>& scores, SymmetricSet set, int columns = 4);
void write_class_curves_png(const std::filesystem::path& path, const std::vector<InstanceScore>& scores,
                            SymmetricSet set);

/// Percentage of `sorted_distances` (ascending) <= threshold: the curve's y at x = threshold.
double accuracy_at(const std::vector<double>& sorted_distances, double threshold);

}  // namespace kg::eval

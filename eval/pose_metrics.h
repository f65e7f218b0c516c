// ADD, ADD-S, ADD(S), the VOCap AUC and the per-class / mean / pooled ("ALL") summary of the YCB-Video
// protocol (reference/facts.md §4). Scoring of whole frames (prediction ↔ ground-truth matching) is in
// eval/scoring.h.
#pragma once

#include <cstdint>
#include <limits>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

namespace kg::eval {

/// A rigid object→camera pose, x_cam = R·x_obj + t, in metres (the convention of YCB-Video meta `poses`).
struct Pose {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
};

/// Model points of one object, in its object frame, metres: (N, 3), one point a row.
using ModelCloud = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;

/// Distance standing for a missed object (no prediction): counts as a failure at every threshold.
inline constexpr double kMissedDistance = std::numeric_limits<double>::infinity();

/// The points of one class plus a k-d tree (nanoflann) over them, built once and shared by every instance of
/// the class. Cheap to copy (the tree is shared, immutable, and safe to query from several threads).
class ModelPoints {
 public:
  ModelPoints() = default;
  /// points: (N, 3) in metres, N >= 1, all finite. Throws kg::Error otherwise (naming `what`, e.g. the file).
  explicit ModelPoints(ModelCloud points, const std::string& what = "model points");

  int64_t size() const;
  bool empty() const { return size() == 0; }
  const ModelCloud& points() const;
  /// Index of the model point nearest to q (object frame, metres). Precondition: !empty().
  int64_t nearest(const Eigen::Vector3d& q) const;

 private:
  struct Impl;
  std::shared_ptr<const Impl> impl_;
};

/// ADD = mean over m ∈ M of ‖(R̂m + t̂) − (Rm + t)‖, metres. Non-finite poses give kMissedDistance.
double pose_add(const ModelPoints& model, const Pose& gt, const Pose& pred);

/// ADD-S ("adi") = mean over m ∈ M of min over m' ∈ M of ‖(Rm + t) − (R̂m' + t̂)‖: each ground-truth-posed
/// point is matched to its nearest prediction-posed point (this direction, as in the toolbox and FFB6D). The
/// nearest neighbour is found in the model's k-d tree by mapping the query into the predicted object frame,
/// R̂ᵀ(Rm + t − t̂); that equals the camera-space nearest neighbour when R̂ is a rotation (BOP CSV input is
/// checked to 1e-3), and the reported distance is always recomputed in camera space. Non-finite poses give
/// kMissedDistance.
double pose_adds(const ModelPoints& model, const Pose& gt, const Pose& pred);

/// Which classes count as symmetric in ADD(S): the PoseCNN/FFB6D set {13,16,19,20,21} (the default, and the
/// one papers on YCB-Video report) or BOP's ycbv list {1,13,14,16,18,19,20,21}.
enum class SymmetricSet { ycb, bop };

bool is_symmetric(int class_id, SymmetricSet set);
/// "ycb" or "bop".
std::string_view symmetric_set_name(SymmetricSet set);
/// Parses "ycb" / "bop"; throws kg::Error naming the value otherwise.
SymmetricSet parse_symmetric_set(std::string_view name);

/// VOCap AUC of the accuracy–threshold curve over [0, max_threshold], in percent, exactly as
/// YCB_Video_toolbox plot_accuracy_keyframe.m / FFB6D cal_auc: distances > max_threshold (and NaN) become ∞;
/// sort; accuracy of the k-th is k/n with n = all instances (∞ included); keep the m finite ones; rec = [0,
/// d_1..d_m, max_threshold], prec = [0, 1/n..m/n, m/n]; running max of prec; AP = Σ over indices where rec
/// changes of Δrec·prec, divided by max_threshold (the toolbox's ·10 for 0.1 m). Empty input or no finite
/// value gives 0.
double pose_auc(const std::vector<double>& distances, double max_threshold = 0.1);

/// Percentage of distances strictly below threshold (∞ counted in the denominator); 0 for empty input.
double pose_accuracy_below(const std::vector<double>& distances, double threshold);

/// The distances of one ground-truth instance. add/adds are kMissedDistance when the object was not
/// predicted.
struct InstanceScore {
  int class_id = 0;
  std::string frame;  // "0048/000001"; informational
  bool found = false;
  double add = kMissedDistance;
  double adds = kMissedDistance;
  // Diagnostics beside the metrics (not part of the protocol): the translation error ‖t̂ − t‖ in metres and
  // the angle of R̂ᵀR in degrees (not symmetry-aware); infinite when missed.
  double t_err = kMissedDistance;
  double r_err_deg = kMissedDistance;
  // Orientation diagnostics (found instances only): the rotation error modulo the class's bare-shape symmetry
  // (eval/shape_symmetry.h; infinite when missed) and the true and predicted yaw about the true z axis
  // (eval/orientation.h; NaN when missed or undefined).
  double r_err_shape_deg = kMissedDistance;
  double yaw_true_deg = std::numeric_limits<double>::quiet_NaN();
  double yaw_pred_deg = std::numeric_limits<double>::quiet_NaN();
};

/// Angle of the relative rotation R̂ᵀR in degrees, in [0, 180].
double rotation_error_deg(const Eigen::Matrix3d& gt, const Eigen::Matrix3d& pred);

/// ADD(S) distance of an instance: ADD-S for symmetric classes, ADD otherwise.
double addsym_distance(const InstanceScore& s, SymmetricSet set);

/// The four numbers of a table row, all in percent: AUCs with the 0.1 m cap, and ADD-S < 2 cm accuracy.
struct MetricRow {
  double add_auc = 0;     // ADD
  double adds_auc = 0;    // ADD-S
  double addsym_auc = 0;  // ADD(S)
  double adds_2cm = 0;    // ADD-S < 0.02 m
};

/// Where the error comes from, over the found instances: median translation error (all classes) and median
/// rotation error (asymmetric classes of the symmetric set only: a symmetric object's angle is ambiguous).
/// NaN when there is no such instance.
struct PoseErrorStats {
  int64_t found = 0;             // instances with a prediction
  double median_t_cm = 0;        // median ‖t̂ − t‖, cm
  double p90_t_cm = 0;           // 90th percentile of ‖t̂ − t‖, cm
  int64_t asymmetric_found = 0;  // found instances of asymmetric classes
  double median_r_deg = 0;       // median rotation angle error of those, degrees
  double p90_r_deg = 0;          // 90th percentile, degrees
};

/// Does the model learn orientation? Over the found instances (degrees; NaN where there is none):
///  - yaw: the true and predicted yaw about the true z axis (the table normal; eval/orientation.h) of the
///    instances where both are defined; their circular standard deviations (a model stuck at one rotation
///    per class has a predicted spread far below the true one; NaN below 2 instances) and the median
///    |predicted − true| yaw, wrapped to [0, 180]. Raw yaw: a box turned 180° about z counts as 180 off.
///  - rotation: the median full rotation error (every class, symmetric ones too) and the median error modulo
///    the bare shape's symmetry (shape_symmetry.h) over the same instances.
/// In EvalSummary (ALL) the two spreads are the MEANS of the per-class spreads over the classes whose shape
/// fixes the yaw (shape_fixes_yaw: not the cans and the bowl) with a spread (`yaw_classes` of them), the yaw
/// error median pools those classes' instances, and the rotation medians pool every found instance.
struct OrientationStats {
  int64_t yaw_found = 0;    // instances with both yaws defined
  int64_t yaw_classes = 0;  // ALL only: classes averaged into the spreads
  double pred_yaw_spread_deg = std::numeric_limits<double>::quiet_NaN();
  double true_yaw_spread_deg = std::numeric_limits<double>::quiet_NaN();
  double median_yaw_err_deg = std::numeric_limits<double>::quiet_NaN();
  int64_t rotation_found = 0;  // instances with a finite rotation error
  double median_r_full_deg = std::numeric_limits<double>::quiet_NaN();
  double median_r_shape_deg = std::numeric_limits<double>::quiet_NaN();
};

/// The network's keypoint offsets against the ground truth's, over the sampled points whose ground-truth
/// label is the class: sum_cm[k] = Σ ‖predicted − true offset of keypoint k‖ in cm over `points` points.
/// Only a network evaluation has them (eval/model_predict.h); empty otherwise.
struct KeypointOffsetStats {
  int64_t points = 0;
  std::vector<double> sum_cm;  // one per keypoint
  bool empty() const { return points == 0; }
  /// sum_cm / points (empty when there are no points).
  std::vector<double> mean_cm() const;
  /// The mean over keypoints of mean_cm(); NaN when empty.
  double mean_over_keypoints_cm() const;
  /// Adds another accumulation (same number of keypoints, or this one empty); throws kg::Error otherwise.
  void merge(const KeypointOffsetStats& other);
};

/// The network's segmentation of the sampled points against their ground-truth labels: a confusion matrix of
/// point counts, confusion[truth * num_classes + predicted] (class 0 = background). Only a network evaluation
/// has it (eval/model_predict.h); empty otherwise. Percentages are NaN where their denominator is 0.
struct SegmentationStats {
  int64_t num_classes = 0;
  std::vector<int64_t> confusion;
  bool empty() const { return points() == 0; }
  int64_t points() const;
  /// Adds one point; throws kg::Error when a label is outside [0, num_classes).
  void add(int64_t truth, int64_t predicted);
  /// Adds another accumulation (same num_classes, or this one empty); throws kg::Error otherwise.
  void merge(const SegmentationStats& other);
  int64_t truth_points(int64_t c) const;      // points whose true label is c (0 outside the classes)
  int64_t predicted_points(int64_t c) const;  // points predicted as c
  double accuracy_pct() const;                // points labelled with their true class
  double iou_pct(int64_t c) const;            // |truth c ∩ predicted c| / |truth c ∪ predicted c|
  double recall_pct(int64_t c) const;         // of the points of class c, those predicted c
  double precision_pct(int64_t c) const;
  /// Mean IoU over the object classes (1..C-1) that have a ground-truth point.
  double mean_iou_pct() const;
};

/// One class's row of a SegmentationStats (NaN without a network evaluation).
struct SegmentationRow {
  int64_t points = 0;  // sampled points whose true label is the class
  double iou_pct = std::numeric_limits<double>::quiet_NaN();
  double recall_pct = std::numeric_limits<double>::quiet_NaN();
  double precision_pct = std::numeric_limits<double>::quiet_NaN();
};

struct ClassRow {
  int id = 0;             // 1..21
  std::string name;       // "002_master_chef_can"
  int64_t instances = 0;  // ground-truth instances (missed ones included)
  int64_t missed = 0;     // instances without a prediction
  MetricRow metrics;
  PoseErrorStats errors;  // the class's found instances (rotation: NaN for a symmetric class)
  OrientationStats orientation;
  KeypointOffsetStats kp_offsets;  // empty unless set by add_keypoint_offsets
  SegmentationRow segmentation;    // unset unless set by add_segmentation
};

/// Per-class rows (classes with at least one instance, by id), and the two summary rows that papers confuse:
///  - mean: the mean of the per-class numbers over the classes present ("average of all objects");
///  - all:  the metrics of all instances pooled together ("ALL", the number in PoseCNN/FFB6D tables).
struct EvalSummary {
  std::vector<ClassRow> classes;
  MetricRow mean;
  MetricRow all;
  int64_t instances = 0;
  int64_t missed = 0;
  SymmetricSet symmetric = SymmetricSet::ycb;
  PoseErrorStats errors;                 // ALL instances
  OrientationStats orientation;          // ALL (see OrientationStats for the means over classes)
  KeypointOffsetStats kp_offsets;        // every class's points pooled
  SegmentationStats segmentation;        // every sampled point of the evaluated frames
  SegmentationStats pixel_segmentation;  // every pixel, by the pixel head (model.pixel_seg_head), else empty
};

/// Builds the summary. Throws kg::Error for a class id outside 1..21.
EvalSummary summarize(const std::vector<InstanceScore>& scores, SymmetricSet set = SymmetricSet::ycb);

/// Sets the rows' kp_offsets from per-class accumulations (by class id; classes without a row are pooled into
/// ALL only) and the pooled ALL.
void add_keypoint_offsets(EvalSummary& s, const std::map<int, KeypointOffsetStats>& by_class);

/// Sets s.segmentation and each class row's SegmentationRow from a network evaluation's confusion matrix of
/// the sampled points, and s.pixel_segmentation (that of the pixel head over all pixels, empty without one).
void add_segmentation(EvalSummary& s, const SegmentationStats& seg, const SegmentationStats& pixels = {});

}  // namespace kg::eval

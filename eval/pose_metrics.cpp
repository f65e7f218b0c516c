// ADD / ADD-S distances on a shared k-d tree, the VOCap AUC and the per-class / mean / ALL summary.
#include "eval/pose_metrics.h"

#include <algorithm>
#include <cmath>
#include <map>

#include <nanoflann.hpp>

#include "core/check.h"
#include "data/ycb_classes.h"
#include "eval/orientation.h"
#include "eval/shape_symmetry.h"

namespace kg::eval {

// nanoflann reads the points straight from the (N, 3) row-major matrix.
struct CloudAdaptor {
  const ModelCloud* cloud;
  size_t kdtree_get_point_count() const { return static_cast<size_t>(cloud->rows()); }
  double kdtree_get_pt(size_t i, size_t d) const {
    return (*cloud)(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(d));
  }
  template <class Box>
  bool kdtree_get_bbox(Box&) const {
    return false;
  }
};

using KdTree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, CloudAdaptor>,
                                                   CloudAdaptor, 3, uint32_t>;

struct ModelPoints::Impl {
  ModelCloud cloud;
  CloudAdaptor adaptor;
  std::unique_ptr<KdTree> tree;
};

ModelPoints::ModelPoints(ModelCloud points, const std::string& what) {
  KG_CHECK(points.rows() >= 1, what, ": expected at least one point, got none");
  KG_CHECK(points.allFinite(), what, ": contains non-finite coordinates");
  auto impl = std::make_shared<Impl>();
  impl->cloud = std::move(points);
  impl->adaptor.cloud = &impl->cloud;
  // Leaf size 10: a few hundred nodes for ~2.6k points; the constructor builds the tree (once per class).
  impl->tree = std::make_unique<KdTree>(3, impl->adaptor, nanoflann::KDTreeSingleIndexAdaptorParams(10));
  impl_ = std::move(impl);
}

int64_t ModelPoints::size() const { return impl_ ? impl_->cloud.rows() : 0; }

const ModelCloud& ModelPoints::points() const {
  KG_CHECK(impl_, "ModelPoints::points: empty model");
  return impl_->cloud;
}

int64_t ModelPoints::nearest(const Eigen::Vector3d& q) const {
  KG_CHECK(impl_, "ModelPoints::nearest: empty model");
  uint32_t index = 0;
  double dist2 = 0;
  nanoflann::KNNResultSet<double, uint32_t> result(1);
  result.init(&index, &dist2);
  impl_->tree->findNeighbors(result, q.data(), nanoflann::SearchParams());
  return index;
}

namespace {

bool pose_finite(const Pose& p) { return p.R.allFinite() && p.t.allFinite(); }

}  // namespace

double pose_add(const ModelPoints& model, const Pose& gt, const Pose& pred) {
  KG_CHECK(!model.empty(), "pose_add: empty model");
  if (!pose_finite(pred) || !pose_finite(gt)) return kMissedDistance;
  const ModelCloud& m = model.points();
  // (R̂ − R)·m + (t̂ − t): one 3×3 product per point instead of two.
  const Eigen::Matrix3d dR = pred.R - gt.R;
  const Eigen::Vector3d dt = pred.t - gt.t;
  double sum = 0;
  for (Eigen::Index i = 0; i < m.rows(); ++i) {
    sum += (dR * m.row(i).transpose() + dt).norm();
  }
  return sum / static_cast<double>(m.rows());
}

double pose_adds(const ModelPoints& model, const Pose& gt, const Pose& pred) {
  KG_CHECK(!model.empty(), "pose_adds: empty model");
  if (!pose_finite(pred) || !pose_finite(gt)) return kMissedDistance;
  const ModelCloud& m = model.points();
  // Query in the predicted object frame: q_obj = R̂ᵀ(R m + t − t̂) = A m + b.
  const Eigen::Matrix3d A = pred.R.transpose() * gt.R;
  const Eigen::Vector3d b = pred.R.transpose() * (gt.t - pred.t);
  double sum = 0;
  for (Eigen::Index i = 0; i < m.rows(); ++i) {
    const Eigen::Vector3d mi = m.row(i).transpose();
    const int64_t j = model.nearest(A * mi + b);
    const Eigen::Vector3d mj = m.row(static_cast<Eigen::Index>(j)).transpose();
    sum += ((gt.R * mi + gt.t) - (pred.R * mj + pred.t)).norm();
  }
  return sum / static_cast<double>(m.rows());
}

bool is_symmetric(int class_id, SymmetricSet set) {
  if (set == SymmetricSet::ycb) {
    return std::find(data::kYcbSymmetricIds.begin(), data::kYcbSymmetricIds.end(), class_id) !=
           data::kYcbSymmetricIds.end();
  }
  return std::find(data::kBopYcbvSymmetricIds.begin(), data::kBopYcbvSymmetricIds.end(), class_id) !=
         data::kBopYcbvSymmetricIds.end();
}

std::string_view symmetric_set_name(SymmetricSet set) { return set == SymmetricSet::ycb ? "ycb" : "bop"; }

SymmetricSet parse_symmetric_set(std::string_view name) {
  if (name == "ycb") return SymmetricSet::ycb;
  if (name == "bop") return SymmetricSet::bop;
  KG_FAIL("unknown symmetric set '", name,
          "': expected 'ycb' ({13,16,19,20,21}) or 'bop' ({1,13,14,16,18,19,20,21})");
}

double pose_auc(const std::vector<double>& distances, double max_threshold) {
  KG_CHECK(max_threshold > 0, "pose_auc: max_threshold must be > 0, got ", max_threshold);
  const size_t n = distances.size();
  if (n == 0) return 0.0;
  // Toolbox step 1: D(D > max) = inf (NaN, a broken pose, is a failure too); sort ascending.
  std::vector<double> d(distances);
  for (double& x : d) {
    if (!(x <= max_threshold)) x = kMissedDistance;
  }
  std::sort(d.begin(), d.end());
  // accuracy(k) = k / n over all n (∞ included); VOCap then keeps only the finite entries.
  std::vector<double> rec{0.0};
  std::vector<double> prec{0.0};
  for (size_t k = 0; k < n; ++k) {
    if (!std::isfinite(d[k])) break;  // sorted: every ∞ is at the end
    rec.push_back(d[k]);
    prec.push_back(static_cast<double>(k + 1) / static_cast<double>(n));
  }
  if (rec.size() == 1) return 0.0;  // no finite value
  const double last_prec = prec.back();
  rec.push_back(max_threshold);
  prec.push_back(last_prec);
  for (size_t i = 1; i < prec.size(); ++i) prec[i] = std::max(prec[i], prec[i - 1]);
  // Sum over the indices where rec changes; ties contribute zero-width steps and are skipped as in VOCap.
  double ap = 0.0;
  for (size_t i = 1; i < rec.size(); ++i) {
    if (rec[i] != rec[i - 1]) ap += (rec[i] - rec[i - 1]) * prec[i];
  }
  return 100.0 * ap / max_threshold;
}

double pose_accuracy_below(const std::vector<double>& distances, double threshold) {
  if (distances.empty()) return 0.0;
  const auto hits =
      std::count_if(distances.begin(), distances.end(), [&](double x) { return x < threshold; });
  return 100.0 * static_cast<double>(hits) / static_cast<double>(distances.size());
}

double addsym_distance(const InstanceScore& s, SymmetricSet set) {
  return is_symmetric(s.class_id, set) ? s.adds : s.add;
}

namespace {

MetricRow metric_row(const std::vector<InstanceScore>& scores, SymmetricSet set) {
  std::vector<double> add, adds, addsym;
  add.reserve(scores.size());
  adds.reserve(scores.size());
  addsym.reserve(scores.size());
  for (const InstanceScore& s : scores) {
    add.push_back(s.add);
    adds.push_back(s.adds);
    addsym.push_back(addsym_distance(s, set));
  }
  MetricRow r;
  r.add_auc = pose_auc(add);
  r.adds_auc = pose_auc(adds);
  r.addsym_auc = pose_auc(addsym);
  r.adds_2cm = pose_accuracy_below(adds, 0.02);
  return r;
}

}  // namespace

double rotation_error_deg(const Eigen::Matrix3d& gt, const Eigen::Matrix3d& pred) {
  // trace(R̂ᵀR) = 1 + 2 cos θ, clamped against rounding.
  const double c = std::clamp(((pred.transpose() * gt).trace() - 1.0) / 2.0, -1.0, 1.0);
  return std::acos(c) * 180.0 / M_PI;
}

namespace {

// Linear interpolation between order statistics (numpy's default); v is sorted, non-empty.
double quantile_sorted(const std::vector<double>& v, double q) {
  const double pos = q * static_cast<double>(v.size() - 1);
  const size_t lo = static_cast<size_t>(pos);
  const size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (pos - static_cast<double>(lo)) * (v[hi] - v[lo]);
}

// Quantile q of v (any order), NaN when v is empty.
double quantile_or_nan(std::vector<double> v, double q) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::sort(v.begin(), v.end());
  return quantile_sorted(v, q);
}

PoseErrorStats error_stats(const std::vector<InstanceScore>& scores, SymmetricSet set) {
  std::vector<double> t, r;
  for (const InstanceScore& s : scores) {
    if (!s.found || !std::isfinite(s.t_err)) continue;
    t.push_back(s.t_err * 100.0);
    if (!is_symmetric(s.class_id, set) && std::isfinite(s.r_err_deg)) r.push_back(s.r_err_deg);
  }
  PoseErrorStats e;
  e.found = static_cast<int64_t>(t.size());
  e.asymmetric_found = static_cast<int64_t>(r.size());
  e.median_t_cm = quantile_or_nan(t, 0.5);
  e.p90_t_cm = quantile_or_nan(t, 0.9);
  e.median_r_deg = quantile_or_nan(r, 0.5);
  e.p90_r_deg = quantile_or_nan(r, 0.9);
  return e;
}

// The yaw pairs and rotation errors of `scores`; `with_yaw` selects the instances whose yaws are taken.
struct OrientationSamples {
  std::vector<double> yaw_true, yaw_pred, yaw_err, r_full, r_shape;
};

OrientationSamples orientation_samples(const std::vector<InstanceScore>& scores, bool (*with_yaw)(int)) {
  OrientationSamples o;
  for (const InstanceScore& s : scores) {
    if (!s.found) continue;
    if (std::isfinite(s.r_err_deg) && std::isfinite(s.r_err_shape_deg)) {
      o.r_full.push_back(s.r_err_deg);
      o.r_shape.push_back(s.r_err_shape_deg);
    }
    if (std::isfinite(s.yaw_true_deg) && std::isfinite(s.yaw_pred_deg) && with_yaw(s.class_id)) {
      o.yaw_true.push_back(s.yaw_true_deg);
      o.yaw_pred.push_back(s.yaw_pred_deg);
      o.yaw_err.push_back(angle_distance_deg(s.yaw_pred_deg, s.yaw_true_deg));
    }
  }
  return o;
}

OrientationStats orientation_medians(const OrientationSamples& o) {
  OrientationStats st;
  st.yaw_found = static_cast<int64_t>(o.yaw_err.size());
  st.median_yaw_err_deg = quantile_or_nan(o.yaw_err, 0.5);
  st.rotation_found = static_cast<int64_t>(o.r_full.size());
  st.median_r_full_deg = quantile_or_nan(o.r_full, 0.5);
  st.median_r_shape_deg = quantile_or_nan(o.r_shape, 0.5);
  return st;
}

bool any_class(int) { return true; }

OrientationStats class_orientation(const std::vector<InstanceScore>& scores) {
  const OrientationSamples o = orientation_samples(scores, any_class);
  OrientationStats st = orientation_medians(o);
  st.pred_yaw_spread_deg = circular_std_deg(o.yaw_pred);
  st.true_yaw_spread_deg = circular_std_deg(o.yaw_true);
  return st;
}

// ALL: spreads are per class (pooling classes would count different per-class rotations as spread).
OrientationStats pooled_orientation(const std::vector<ClassRow>& rows,
                                    const std::vector<InstanceScore>& scores) {
  OrientationStats st = orientation_medians(orientation_samples(scores, shape_fixes_yaw));
  double pred = 0, truth = 0;
  for (const ClassRow& r : rows) {
    const OrientationStats& c = r.orientation;
    if (!shape_fixes_yaw(r.id) || !std::isfinite(c.pred_yaw_spread_deg)) continue;
    pred += c.pred_yaw_spread_deg;
    truth += c.true_yaw_spread_deg;
    ++st.yaw_classes;
  }
  if (st.yaw_classes > 0) {
    st.pred_yaw_spread_deg = pred / static_cast<double>(st.yaw_classes);
    st.true_yaw_spread_deg = truth / static_cast<double>(st.yaw_classes);
  }
  return st;
}

}  // namespace

EvalSummary summarize(const std::vector<InstanceScore>& scores, SymmetricSet set) {
  std::map<int, std::vector<InstanceScore>> by_class;
  for (const InstanceScore& s : scores) {
    KG_CHECK(s.class_id >= 1 && s.class_id <= data::kNumYcbObjects, "summarize: class id ", s.class_id,
             " (frame ", s.frame, ") outside 1..", data::kNumYcbObjects);
    by_class[s.class_id].push_back(s);
  }
  EvalSummary out;
  out.symmetric = set;
  for (const auto& [id, list] : by_class) {
    ClassRow row;
    row.id = id;
    row.name = std::string(data::ycb_class_name(id));
    row.instances = static_cast<int64_t>(list.size());
    row.missed = std::count_if(list.begin(), list.end(), [](const InstanceScore& s) { return !s.found; });
    row.metrics = metric_row(list, set);
    row.errors = error_stats(list, set);
    row.orientation = class_orientation(list);
    out.instances += row.instances;
    out.missed += row.missed;
    out.classes.push_back(std::move(row));
  }
  if (!out.classes.empty()) {
    const double k = static_cast<double>(out.classes.size());
    for (const ClassRow& c : out.classes) {
      out.mean.add_auc += c.metrics.add_auc;
      out.mean.adds_auc += c.metrics.adds_auc;
      out.mean.addsym_auc += c.metrics.addsym_auc;
      out.mean.adds_2cm += c.metrics.adds_2cm;
    }
    out.mean.add_auc /= k;
    out.mean.adds_auc /= k;
    out.mean.addsym_auc /= k;
    out.mean.adds_2cm /= k;
  }
  out.all = metric_row(scores, set);
  out.errors = error_stats(scores, set);
  out.orientation = pooled_orientation(out.classes, scores);
  return out;
}

std::vector<double> KeypointOffsetStats::mean_cm() const {
  std::vector<double> m;
  if (points == 0) return m;
  for (double x : sum_cm) m.push_back(x / static_cast<double>(points));
  return m;
}

double KeypointOffsetStats::mean_over_keypoints_cm() const {
  const std::vector<double> m = mean_cm();
  if (m.empty()) return std::numeric_limits<double>::quiet_NaN();
  double total = 0;
  for (double x : m) total += x;
  return total / static_cast<double>(m.size());
}

void KeypointOffsetStats::merge(const KeypointOffsetStats& other) {
  if (other.empty()) return;
  if (sum_cm.empty()) sum_cm.assign(other.sum_cm.size(), 0.0);
  KG_CHECK(sum_cm.size() == other.sum_cm.size(), "KeypointOffsetStats::merge: ", sum_cm.size(), " and ",
           other.sum_cm.size(), " keypoints");
  for (size_t k = 0; k < sum_cm.size(); ++k) sum_cm[k] += other.sum_cm[k];
  points += other.points;
}

void add_keypoint_offsets(EvalSummary& s, const std::map<int, KeypointOffsetStats>& by_class) {
  s.kp_offsets = {};
  for (ClassRow& row : s.classes) {
    auto it = by_class.find(row.id);
    if (it != by_class.end()) row.kp_offsets = it->second;
  }
  for (const auto& [id, k] : by_class) s.kp_offsets.merge(k);
}

int64_t SegmentationStats::points() const {
  int64_t n = 0;
  for (int64_t v : confusion) n += v;
  return n;
}

void SegmentationStats::add(int64_t truth, int64_t predicted) {
  KG_CHECK(num_classes > 0 && static_cast<int64_t>(confusion.size()) == num_classes * num_classes,
           "SegmentationStats: num_classes ", num_classes, " and a confusion matrix of ", confusion.size(),
           " entries do not fit");
  KG_CHECK(truth >= 0 && truth < num_classes && predicted >= 0 && predicted < num_classes,
           "SegmentationStats: labels (", truth, ", ", predicted, ") outside [0, ", num_classes, ")");
  ++confusion[static_cast<size_t>(truth * num_classes + predicted)];
}

void SegmentationStats::merge(const SegmentationStats& other) {
  if (other.empty()) return;
  if (empty()) {
    *this = other;
    return;
  }
  KG_CHECK(num_classes == other.num_classes, "SegmentationStats::merge: ", num_classes, " and ",
           other.num_classes, " classes");
  for (size_t i = 0; i < confusion.size(); ++i) confusion[i] += other.confusion[i];
}

namespace {

double percent(int64_t num, int64_t den) {
  return den > 0 ? 100.0 * static_cast<double>(num) / static_cast<double>(den)
                 : std::numeric_limits<double>::quiet_NaN();
}

}  // namespace

double SegmentationStats::accuracy_pct() const {
  int64_t right = 0;
  for (int64_t c = 0; c < num_classes; ++c) right += confusion[static_cast<size_t>(c * num_classes + c)];
  return percent(right, points());
}

int64_t SegmentationStats::truth_points(int64_t c) const {
  int64_t n = 0;
  if (c >= 0 && c < num_classes)
    for (int64_t k = 0; k < num_classes; ++k) n += confusion[static_cast<size_t>(c * num_classes + k)];
  return n;
}

int64_t SegmentationStats::predicted_points(int64_t c) const {
  int64_t n = 0;
  if (c >= 0 && c < num_classes)
    for (int64_t k = 0; k < num_classes; ++k) n += confusion[static_cast<size_t>(k * num_classes + c)];
  return n;
}

double SegmentationStats::iou_pct(int64_t c) const {
  if (c < 0 || c >= num_classes) return std::numeric_limits<double>::quiet_NaN();
  const int64_t both = confusion[static_cast<size_t>(c * num_classes + c)];
  return percent(both, truth_points(c) + predicted_points(c) - both);
}

double SegmentationStats::recall_pct(int64_t c) const {
  if (c < 0 || c >= num_classes) return std::numeric_limits<double>::quiet_NaN();
  return percent(confusion[static_cast<size_t>(c * num_classes + c)], truth_points(c));
}

double SegmentationStats::precision_pct(int64_t c) const {
  if (c < 0 || c >= num_classes) return std::numeric_limits<double>::quiet_NaN();
  return percent(confusion[static_cast<size_t>(c * num_classes + c)], predicted_points(c));
}

double SegmentationStats::mean_iou_pct() const {
  double sum = 0;
  int64_t n = 0;
  for (int64_t c = 1; c < num_classes; ++c) {
    if (truth_points(c) == 0) continue;
    sum += iou_pct(c);
    ++n;
  }
  return n > 0 ? sum / static_cast<double>(n) : std::numeric_limits<double>::quiet_NaN();
}

void add_segmentation(EvalSummary& s, const SegmentationStats& seg, const SegmentationStats& pixels) {
  s.segmentation = seg;
  s.pixel_segmentation = pixels;
  for (ClassRow& row : s.classes) {
    row.segmentation = {};
    if (seg.empty() || row.id >= seg.num_classes) continue;
    row.segmentation.points = seg.truth_points(row.id);
    row.segmentation.iou_pct = seg.iou_pct(row.id);
    row.segmentation.recall_pct = seg.recall_pct(row.id);
    row.segmentation.precision_pct = seg.precision_pct(row.id);
  }
}

}  // namespace kg::eval

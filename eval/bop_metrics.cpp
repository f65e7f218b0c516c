#include "eval/bop_metrics.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Geometry>

#include "core/check.h"

namespace kg::eval {

std::vector<SymmetryTransform> symmetry_transformations(const std::vector<Eigen::Matrix4d>& discrete,
                                                        const std::vector<ContinuousSymmetry>& continuous,
                                                        double max_sym_disc_step) {
  KG_CHECK(max_sym_disc_step > 0 && std::isfinite(max_sym_disc_step),
           "symmetry_transformations: max_sym_disc_step must be > 0, got ", max_sym_disc_step);
  std::vector<SymmetryTransform> disc(1);  // the identity first
  for (size_t i = 0; i < discrete.size(); ++i) {
    KG_CHECK(discrete[i].allFinite(), "symmetries_discrete[", i, "] is not finite");
    SymmetryTransform s;
    s.R = discrete[i].topLeftCorner<3, 3>();
    s.t = discrete[i].topRightCorner<3, 1>();
    disc.push_back(s);
  }
  std::vector<SymmetryTransform> cont;
  for (size_t i = 0; i < continuous.size(); ++i) {
    const ContinuousSymmetry& c = continuous[i];
    KG_CHECK(c.axis.allFinite() && c.offset.allFinite() && c.axis.norm() > 0, "symmetries_continuous[", i,
             "]: expected a finite non-zero axis and a finite offset");
    const int steps = static_cast<int>(std::ceil(M_PI / max_sym_disc_step));
    const double step = 2.0 * M_PI / steps;
    for (int k = 0; k < steps; ++k) {
      SymmetryTransform s;
      s.R = Eigen::AngleAxisd(k * step, c.axis.normalized()).toRotationMatrix();
      s.t = -s.R * c.offset + c.offset;
      cont.push_back(s);
    }
  }
  if (cont.empty()) return disc;
  std::vector<SymmetryTransform> all;
  for (const SymmetryTransform& d : disc)
    for (const SymmetryTransform& c : cont) {
      SymmetryTransform s;
      s.R = c.R * d.R;
      s.t = c.R * d.t + c.t;
      all.push_back(s);
    }
  return all;
}

namespace {

void check_inputs(const ModelCloud& pts, const std::vector<SymmetryTransform>& syms, const char* what) {
  KG_CHECK(pts.rows() > 0, what, ": the model has no points");
  KG_CHECK(!syms.empty(), what, ": no symmetry transformation (at least the identity)");
}

template <typename Distance>
double min_over_symmetries(const ModelCloud& pts, const Pose& gt, const std::vector<SymmetryTransform>& syms,
                           Distance&& dist) {
  double best = std::numeric_limits<double>::infinity();
  for (const SymmetryTransform& s : syms) {
    const Eigen::Matrix3d R = gt.R * s.R;
    const Eigen::Vector3d t = gt.R * s.t + gt.t;
    double worst = 0;
    for (Eigen::Index i = 0; i < pts.rows() && worst < best; ++i) {
      const Eigen::Vector3d x = pts.row(i).transpose();
      worst = std::max(worst, dist(x, R * x + t));
    }
    best = std::min(best, worst);
  }
  return best;
}

Eigen::Vector2d project(const Eigen::Matrix3d& K, const Eigen::Vector3d& x) {
  const Eigen::Vector3d p = K * x;
  return p.head<2>() / p.z();
}

}  // namespace

double mssd(const ModelCloud& pts, const Pose& est, const Pose& gt,
            const std::vector<SymmetryTransform>& syms) {
  check_inputs(pts, syms, "mssd");
  return min_over_symmetries(pts, gt, syms, [&](const Eigen::Vector3d& x, const Eigen::Vector3d& g) {
    return (est.R * x + est.t - g).norm();
  });
}

double mspd(const ModelCloud& pts, const Pose& est, const Pose& gt, const Eigen::Matrix3d& K,
            const std::vector<SymmetryTransform>& syms) {
  check_inputs(pts, syms, "mspd");
  return min_over_symmetries(pts, gt, syms, [&](const Eigen::Vector3d& x, const Eigen::Vector3d& g) {
    return (project(K, est.R * x + est.t) - project(K, g)).norm();
  });
}

cv::Mat depth_to_distance(const cv::Mat& depth, const Eigen::Matrix3d& K) {
  KG_CHECK(depth.type() == CV_32F || depth.type() == CV_64F,
           "depth_to_distance: expected a CV_32F or CV_64F ", "depth image in metres, got type ",
           depth.type());
  cv::Mat d;
  depth.convertTo(d, CV_64F);
  cv::Mat out(d.size(), CV_64F);
  for (int v = 0; v < d.rows; ++v)
    for (int u = 0; u < d.cols; ++u) {
      const double z = d.at<double>(v, u);
      const double x = (u - K(0, 2)) / K(0, 0) * z, y = (v - K(1, 2)) / K(1, 1) * z;
      out.at<double>(v, u) = std::sqrt(x * x + y * y + z * z);
    }
  return out;
}

std::vector<double> vsd(const cv::Mat& depth_test, const cv::Mat& depth_est, const cv::Mat& depth_gt,
                        const Eigen::Matrix3d& K, double delta, const std::vector<double>& taus,
                        double diameter) {
  KG_CHECK(depth_test.size() == depth_est.size() && depth_test.size() == depth_gt.size(),
           "vsd: the measured and rendered depth images differ in size");
  KG_CHECK(diameter > 0 && std::isfinite(diameter), "vsd: the diameter must be > 0, got ", diameter);
  const cv::Mat test = depth_to_distance(depth_test, K), est = depth_to_distance(depth_est, K),
                gt = depth_to_distance(depth_gt, K);
  // Visibility ("bop19"): the model is visible where it is rendered and not behind the measured surface by
  // more than delta, or where the measurement is missing; the estimate's also where the truth's is and it
  // renders.
  std::vector<double> dists;
  int64_t union_count = 0, inter_count = 0;
  for (int v = 0; v < test.rows; ++v)
    for (int u = 0; u < test.cols; ++u) {
      const double t = test.at<double>(v, u), g = gt.at<double>(v, u), e = est.at<double>(v, u);
      const bool visib_gt = g > 0 && (g - t <= delta || t == 0);
      const bool visib_est = (e > 0 && (e - t <= delta || t == 0)) || (visib_gt && e > 0);
      if (visib_gt || visib_est) ++union_count;
      if (visib_gt && visib_est) {
        ++inter_count;
        dists.push_back(std::abs(g - e) / diameter);
      }
    }
  std::vector<double> errors;
  for (double tau : taus) {
    if (union_count == 0) {
      errors.push_back(1.0);
      continue;
    }
    const auto costs = std::count_if(dists.begin(), dists.end(), [tau](double d) { return d >= tau; });
    errors.push_back(static_cast<double>(costs + (union_count - inter_count)) /
                     static_cast<double>(union_count));
  }
  return errors;
}

std::vector<double> bop19_fraction_thresholds() {
  std::vector<double> t;
  for (int k = 1; k <= 10; ++k) t.push_back(0.05 * k);
  return t;
}

std::vector<double> bop19_mspd_thresholds_px() {
  std::vector<double> t;
  for (int k = 1; k <= 10; ++k) t.push_back(5.0 * k);
  return t;
}

double average_recall(const std::vector<double>& errors, const std::vector<double>& thresholds) {
  KG_CHECK(!thresholds.empty(), "average_recall: no threshold");
  if (errors.empty()) return 0.0;
  double sum = 0;
  for (double th : thresholds) {
    const auto correct = std::count_if(errors.begin(), errors.end(), [th](double e) { return e < th; });
    sum += static_cast<double>(correct) / static_cast<double>(errors.size());
  }
  return sum / static_cast<double>(thresholds.size());
}

double average_recall_vsd(const std::vector<std::vector<double>>& errors,
                          const std::vector<double>& thresholds) {
  KG_CHECK(!thresholds.empty(), "average_recall_vsd: no threshold");
  if (errors.empty()) return 0.0;
  const size_t taus = errors.front().size();
  KG_CHECK(taus > 0, "average_recall_vsd: no tau");
  for (size_t i = 0; i < errors.size(); ++i)
    KG_CHECK(errors[i].size() == taus, "average_recall_vsd: target ", i, " has ", errors[i].size(),
             " errors, ", "expected one per tau (", taus, ")");
  double sum = 0;
  for (size_t k = 0; k < taus; ++k) {
    std::vector<double> at_tau;
    for (const auto& e : errors) at_tau.push_back(e[k]);
    sum += average_recall(at_tau, thresholds);
  }
  return sum / static_cast<double>(taus);
}

}  // namespace kg::eval

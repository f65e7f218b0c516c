#include "eval/icp.h"

#include <algorithm>
#include <cmath>
#include <string>

#include <Eigen/Geometry>

#include "core/check.h"
#include "core/shape.h"
#include "eval/detection.h"
#include "nn/kgpose/keypoint_fit.h"

namespace kg::eval {

IcpResult refine_icp(const ModelPoints& model, const std::vector<Eigen::Vector3d>& scene, const Pose& init,
                     const IcpOptions& opt) {
  KG_CHECK(!model.empty(), "refine_icp: the model has no points");
  KG_CHECK(init.R.allFinite() && init.t.allFinite(), "refine_icp: the initial pose is not finite");
  KG_CHECK(opt.iterations >= 0 && opt.min_inliers >= 3 && opt.max_points >= 3,
           "refine_icp: expected iterations >= 0, min_inliers >= 3 and max_points >= 3, got ", opt.iterations,
           ", ", opt.min_inliers, " and ", opt.max_points);
  KG_CHECK(opt.min_distance > 0 && opt.max_distance >= opt.min_distance && opt.gate_factor > 0,
           "refine_icp: expected 0 < min_distance <= max_distance and gate_factor > 0, got ",
           opt.min_distance, ", ", opt.max_distance, " and ", opt.gate_factor);
  for (size_t i = 0; i < scene.size(); ++i)
    KG_CHECK(scene[i].allFinite(), "refine_icp: scene point ", i, " is not finite");
  IcpResult r;
  r.pose = init;
  // An even subsample (every step-th point) keeps the cost bounded and the result deterministic.
  std::vector<Eigen::Vector3d> pts;
  const size_t step =
      (scene.size() + static_cast<size_t>(opt.max_points) - 1) / static_cast<size_t>(opt.max_points);
  for (size_t i = 0; i < scene.size(); i += std::max<size_t>(1, step)) pts.push_back(scene[i]);
  if (static_cast<int64_t>(pts.size()) < opt.min_inliers) return r;

  const ModelCloud& m = model.points();
  std::vector<int64_t> match(pts.size());
  std::vector<double> dist(pts.size()), sorted;
  std::vector<double> src, dst;  // inlier pairs, K x 3 row-major: model point, scene point
  for (int64_t it = 0; it < opt.iterations; ++it) {
    for (size_t i = 0; i < pts.size(); ++i) {
      const Eigen::Vector3d q = r.pose.R.transpose() * (pts[i] - r.pose.t);  // into the object frame
      match[i] = model.nearest(q);
      dist[i] = (q - m.row(match[i]).transpose()).norm();
    }
    sorted = dist;
    std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() / 2),
                     sorted.end());
    const double gate =
        std::clamp(opt.gate_factor * sorted[sorted.size() / 2], opt.min_distance, opt.max_distance);
    src.clear();
    dst.clear();
    for (size_t i = 0; i < pts.size(); ++i) {
      if (dist[i] > gate) continue;
      for (int d = 0; d < 3; ++d) {
        src.push_back(m(match[i], d));
        dst.push_back(pts[i][d]);
      }
    }
    const auto inliers = static_cast<int64_t>(src.size() / 3);
    if (inliers < opt.min_inliers) break;
    const nn::kgpose::RigidFit f = nn::kgpose::fit_rigid(src.data(), dst.data(), inliers);
    Pose next;
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) next.R(i, j) = f.R[static_cast<size_t>(3 * i + j)];
      next.t(i) = f.t[static_cast<size_t>(i)];
    }
    const double moved_t = (next.t - r.pose.t).norm();
    const double moved_R = Eigen::AngleAxisd(next.R * r.pose.R.transpose()).angle();
    double sq = 0;
    for (int64_t k = 0; k < inliers; ++k) {
      const Eigen::Vector3d a(src[3 * k], src[3 * k + 1], src[3 * k + 2]);
      const Eigen::Vector3d b(dst[3 * k], dst[3 * k + 1], dst[3 * k + 2]);
      sq += (next.R * a + next.t - b).squaredNorm();
    }
    r.pose = next;
    r.iterations = it + 1;
    r.inliers = inliers;
    r.rms = std::sqrt(sq / static_cast<double>(inliers));
    if (moved_t < 1e-5 && moved_R < 1e-4) {
      r.converged = true;
      break;
    }
  }
  return r;
}

std::vector<Eigen::Vector3d> segment_points(const nn::kgpose::KGposeInputs& in, const Tensor& labels,
                                            int64_t b, int64_t cls) {
  KG_CHECK(labels.defined() && labels.dim() == 2 && b >= 0 && b < labels.size(0) && in.points.defined() &&
               in.points.dim() == 3 && in.points.size(0) == labels.size(0) &&
               in.points.size(1) == labels.size(1) && in.points.size(2) >= 3,
           "segment_points: expected labels (B, N) and points (B, N, >= 3) and 0 <= b < B, got labels ",
           labels.defined() ? shape_str(labels.shape()) : std::string("none"), ", points ",
           in.points.defined() ? shape_str(in.points.shape()) : std::string("none"), ", b = ", b);
  const int64_t N = labels.size(1);
  const Tensor lab = labels.contiguous();
  const int64_t* l = lab.data<int64_t>() + b * N;
  std::vector<Eigen::Vector3d> out;
  auto add_rows = [&out](const Tensor& points, int64_t row_begin, const std::vector<int64_t>& rows) {
    const Tensor p = points.contiguous().to(DType::f32);
    const int64_t width = p.size(2);
    const float* base = p.data<float>();
    for (int64_t r : rows) {
      const float* x = base + (row_begin + r) * width;
      out.emplace_back(x[0], x[1], x[2]);
    }
  };
  std::vector<int64_t> rows;
  if (in.dense_points.defined() && in.dense_nearest.defined()) {
    const int64_t P = in.dense_points.size(1);
    KG_CHECK(in.dense_points.dim() == 3 && in.dense_points.size(2) >= 3 && in.dense_nearest.dim() == 2 &&
                 in.dense_nearest.size(1) == P && b < in.dense_points.size(0) && b < in.dense_nearest.size(0),
             "segment_points: dense_points ", shape_str(in.dense_points.shape()), " and dense_nearest ",
             shape_str(in.dense_nearest.shape()), " disagree (expected (B, P, >= 3) and (B, P))");
    const Tensor near = in.dense_nearest.contiguous();
    const int64_t* nn = near.data<int64_t>() + b * P;
    for (int64_t p = 0; p < P; ++p) {
      KG_CHECK(nn[p] < N, "segment_points: dense_nearest names point ", nn[p], " of ", N);
      if (nn[p] >= 0 && l[nn[p]] == cls) rows.push_back(p);
    }
    add_rows(in.dense_points, b * P, rows);
    if (!out.empty()) return out;
    rows.clear();
  }
  for (int64_t n = 0; n < N; ++n)
    if (l[n] == cls) rows.push_back(n);
  add_rows(in.points, b * N, rows);
  return out;
}

int64_t refine_detections(std::vector<std::vector<nn::kgpose::DetectedPose>>& detections,
                          const nn::kgpose::KGposeInputs& in, const Tensor& labels, const ModelSet& models,
                          const IcpOptions& opt) {
  if (opt.iterations == 0) return 0;
  int64_t without_model = 0;
  for (size_t b = 0; b < detections.size(); ++b) {
    for (nn::kgpose::DetectedPose& d : detections[b]) {
      const auto it = models.find(static_cast<int>(d.cls));
      if (it == models.end()) {
        ++without_model;
        continue;
      }
      const Pose p = pose_of(d);
      if (!p.R.allFinite() || !p.t.allFinite()) continue;  // the caller drops it
      const IcpResult r =
          refine_icp(it->second, segment_points(in, labels, static_cast<int64_t>(b), d.cls), p, opt);
      set_pose(d, r.pose);
    }
  }
  return without_model;
}

}  // namespace kg::eval

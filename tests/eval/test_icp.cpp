// ICP refinement of a pose on a segment's depth points: convergence from a wrong start on a partial, noisy
// view with outliers, its stopping rules and errors, the segment's points from the dense pixels, and the
// config keys.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include <Eigen/Geometry>

#include "core/check.h"
#include "core/tensor.h"
#include "data/synth/dataset_writer.h"
#include "eval/baseline.h"
#include "eval/dataset_gt.h"
#include "eval/icp.h"
#include "eval/model_predict.h"
#include "model/config.h"
#include "test_util.h"
#include "tiny_root.h"

using namespace kg::eval;
using Eigen::Matrix3d;
using Eigen::Vector3d;
using kg::eval::test::turn;

namespace {

double angle_deg(const Matrix3d& a, const Matrix3d& b) {
  return Eigen::AngleAxisd(a * b.transpose()).angle() * 180.0 / M_PI;
}

// The surface of an asymmetric object: a 12 x 8 x 5 cm box with a 3 x 3 x 4 cm block on one corner of its
// top.
ModelCloud lumpy_box(int n, uint32_t seed) {
  std::mt19937 g(seed);
  std::uniform_real_distribution<double> u(0, 1);
  auto box_surface = [&](const Vector3d& lo, const Vector3d& hi) {
    const Vector3d e = hi - lo;
    const double areas[3] = {e.y() * e.z(), e.x() * e.z(), e.x() * e.y()};
    const double total = areas[0] + areas[1] + areas[2];
    const double pick = u(g) * total;
    const int axis = pick < areas[0] ? 0 : (pick < areas[0] + areas[1] ? 1 : 2);
    Vector3d p(lo.x() + u(g) * e.x(), lo.y() + u(g) * e.y(), lo.z() + u(g) * e.z());
    p[axis] = u(g) < 0.5 ? lo[axis] : hi[axis];
    return p;
  };
  ModelCloud m(n, 3);
  for (int i = 0; i < n; ++i) {
    const Vector3d p = i % 4 == 0 ? box_surface({0.03, 0.01, 0.025}, {0.06, 0.04, 0.065})
                                  : box_surface({-0.06, -0.04, -0.025}, {0.06, 0.04, 0.025});
    m.row(i) = p.transpose();
  }
  return m;
}

Pose true_pose() {
  Pose p;
  p.R = turn(120, {1, 0.3, -0.2}) * turn(35, Vector3d::UnitZ());
  p.t = Vector3d(0.05, -0.03, 0.8);
  return p;
}

// What the camera sees: the model points nearer the camera than the object's centre (one side), posed, with
// 1 mm of noise in each coordinate.
std::vector<Vector3d> visible_side(const ModelCloud& m, const Pose& p, uint32_t seed) {
  std::mt19937 g(seed);
  std::normal_distribution<double> noise(0, 0.001);
  std::vector<Vector3d> out;
  for (int i = 0; i < m.rows(); ++i) {
    const Vector3d x = p.R * m.row(i).transpose() + p.t;
    if (x.z() < p.t.z()) out.push_back(x + Vector3d(noise(g), noise(g), noise(g)));
  }
  return out;
}

Pose perturbed(const Pose& p, double deg, const Vector3d& axis, const Vector3d& shift) {
  Pose q;
  q.R = turn(deg, axis) * p.R;
  q.t = p.t + shift;
  return q;
}

IcpOptions thirty_iterations() {
  IcpOptions o;
  o.iterations = 30;
  return o;
}

}  // namespace

TEST(Icp, ConvergesFromAWrongStartOnOneNoisySide) {
  const ModelPoints model(lumpy_box(3000, 1));
  const Pose truth = true_pose();
  const std::vector<Vector3d> scene = visible_side(model.points(), truth, 2);
  ASSERT_GT(scene.size(), 1000u);
  const Pose init = perturbed(truth, 15, {0.2, 1, 0.4}, {0.012, -0.008, 0.006});
  const IcpResult r = refine_icp(model, scene, init, thirty_iterations());
  EXPECT_LT(angle_deg(r.pose.R, truth.R), 1.5) << "from " << angle_deg(init.R, truth.R) << " deg";
  EXPECT_LT((r.pose.t - truth.t).norm(), 0.002);
  EXPECT_GE(r.iterations, 2);
  EXPECT_GT(r.inliers, 300);
  EXPECT_LT(r.rms, 0.003);  // the 1 mm noise and the model's sampling
  EXPECT_NEAR(r.pose.R.determinant(), 1.0, 1e-9);
}

TEST(Icp, OutliersInTheSegmentAreLeftOut) {
  // A third of the segment is another object's points 3-8 cm off the object's side (a mislabelled neighbour).
  const ModelPoints model(lumpy_box(3000, 3));
  const Pose truth = true_pose();
  std::vector<Vector3d> scene = visible_side(model.points(), truth, 4);
  std::mt19937 g(5);
  std::uniform_real_distribution<double> u(0, 1);
  const size_t own = scene.size();
  for (size_t i = 0; i < own / 2; ++i)
    scene.push_back(truth.t + Vector3d(0.09 + 0.05 * u(g), -0.04 + 0.08 * u(g), -0.04 + 0.03 * u(g)));
  const Pose init = perturbed(truth, 12, {1, -0.5, 0.3}, {-0.01, 0.005, 0.004});
  const IcpResult r = refine_icp(model, scene, init, thirty_iterations());
  EXPECT_LT(angle_deg(r.pose.R, truth.R), 2.0);
  EXPECT_LT((r.pose.t - truth.t).norm(), 0.003);
  EXPECT_LT(r.inliers, static_cast<int64_t>(own)) << "the neighbour's points must not all be inliers";
}

TEST(Icp, KeepsTheStartWithoutEnoughPointsOrIterations) {
  const ModelPoints model(lumpy_box(500, 6));
  const Pose truth = true_pose();
  const Pose init = perturbed(truth, 10, Vector3d::UnitX(), {0.01, 0, 0});
  std::vector<Vector3d> few = visible_side(model.points(), truth, 7);
  few.resize(5);
  const IcpResult r = refine_icp(model, few, init, thirty_iterations());
  EXPECT_EQ(r.iterations, 0);
  EXPECT_TRUE(r.pose.R.isApprox(init.R) && r.pose.t.isApprox(init.t));
  IcpOptions off;
  const IcpResult r0 = refine_icp(model, visible_side(model.points(), truth, 7), init, off);
  EXPECT_EQ(r0.iterations, 0);
  EXPECT_TRUE(r0.pose.R.isApprox(init.R) && r0.pose.t.isApprox(init.t));
  // Points far from the model everywhere (beyond max_distance): no inlier, the start is kept.
  std::vector<Vector3d> far(100, truth.t + Vector3d(0.5, 0.5, 0.5));
  const IcpResult rf = refine_icp(model, far, init, thirty_iterations());
  EXPECT_EQ(rf.iterations, 0);
  EXPECT_TRUE(rf.pose.t.isApprox(init.t));
}

TEST(Icp, ErrorsNameTheBadInput) {
  const ModelPoints model(lumpy_box(200, 8));
  const Pose ok = true_pose();
  const std::vector<Vector3d> scene = visible_side(model.points(), ok, 9);
  EXPECT_NE(kg::test::error_message([&] {
              refine_icp(ModelPoints(), scene, ok, thirty_iterations());
            }).find("no points"),
            std::string::npos);
  Pose bad = ok;
  bad.t.x() = std::nan("");
  EXPECT_NE(kg::test::error_message([&] {
              refine_icp(model, scene, bad, thirty_iterations());
            }).find("initial pose"),
            std::string::npos);
  std::vector<Vector3d> nan_scene = scene;
  nan_scene[3].y() = INFINITY;
  EXPECT_NE(kg::test::error_message([&] {
              refine_icp(model, nan_scene, ok, thirty_iterations());
            }).find("scene point 3"),
            std::string::npos);
  IcpOptions o = thirty_iterations();
  o.max_distance = 0.001;  // below min_distance
  EXPECT_NE(kg::test::error_message([&] { refine_icp(model, scene, ok, o); }).find("max_distance"),
            std::string::npos);
}

TEST(Icp, SegmentPointsAreTheDensePixelsOfTheClass) {
  // B = 1, N = 3 sampled points labelled {2, 0, 2}; P = 4 pixels, nearest {0, 1, -1, 2}: pixels 0 and 3
  // belong to class 2 (pixel 2 has no depth).
  kg::nn::kgpose::KGposeInputs in;
  in.points = kg::from_vector<float>({1, 1, 1, 0, 0, 0, 2, 2, 2}, {1, 3, 3});
  in.dense_points =
      kg::from_vector<float>({10, 11, 12, 1, 20, 21, 22, 1, 30, 31, 32, 1, 40, 41, 42, 1}, {1, 4, 4});
  in.dense_nearest = kg::from_vector<int64_t>({0, 1, -1, 2}, {1, 4});
  const kg::Tensor labels = kg::from_vector<int64_t>({2, 0, 2}, {1, 3});
  const std::vector<Vector3d> d = segment_points(in, labels, 0, 2);
  ASSERT_EQ(d.size(), 2u);
  EXPECT_EQ(d[0], Vector3d(10, 11, 12));
  EXPECT_EQ(d[1], Vector3d(40, 41, 42));
  // Without dense points: the sampled points of the class.
  in.dense_points = kg::Tensor();
  in.dense_nearest = kg::Tensor();
  const std::vector<Vector3d> s = segment_points(in, labels, 0, 2);
  ASSERT_EQ(s.size(), 2u);
  EXPECT_EQ(s[1], Vector3d(2, 2, 2));
  EXPECT_TRUE(segment_points(in, labels, 0, 5).empty());
  EXPECT_NE(kg::test::error_message([&] { segment_points(in, labels, 1, 2); }).find("0 <= b < B"),
            std::string::npos);
}

TEST(Icp, RefineDetectionsMovesTheDetectionsAndCountsThoseWithoutModel) {
  const ModelCloud cloud = lumpy_box(2000, 10);
  const Pose truth = true_pose();
  const std::vector<Vector3d> scene = visible_side(cloud, truth, 11);
  std::vector<float> pts;
  for (const Vector3d& x : scene)
    for (int k = 0; k < 3; ++k) pts.push_back(static_cast<float>(x[k]));
  const auto N = static_cast<int64_t>(scene.size());
  kg::nn::kgpose::KGposeInputs in;
  in.points = kg::from_vector<float>(pts, {1, N, 3});
  const kg::Tensor labels = kg::from_vector<int64_t>(std::vector<int64_t>(static_cast<size_t>(N), 4), {1, N});
  const Pose init = perturbed(truth, 10, {0, 1, 1}, {0.005, 0.005, 0});
  kg::nn::kgpose::DetectedPose d;
  d.cls = 4;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) d.R[static_cast<size_t>(3 * i + j)] = init.R(i, j);
    d.t[static_cast<size_t>(i)] = init.t(i);
  }
  std::vector<std::vector<kg::nn::kgpose::DetectedPose>> det{{d}};
  ModelSet models;
  models.emplace(4, ModelPoints(cloud));
  EXPECT_EQ(refine_detections(det, in, labels, models, thirty_iterations()), 0);
  Pose out;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) out.R(i, j) = det[0][0].R[static_cast<size_t>(3 * i + j)];
    out.t(i) = det[0][0].t[static_cast<size_t>(i)];
  }
  EXPECT_LT(angle_deg(out.R, truth.R), 2.0);
  EXPECT_LT((out.t - truth.t).norm(), 0.003);
  EXPECT_EQ(refine_detections(det, in, labels, models, IcpOptions{}), 0) << "off: nothing to do";
  // A class without model points keeps its pose and is counted.
  det[0][0].cls = 7;
  const auto before = det[0][0].R;
  EXPECT_EQ(refine_detections(det, in, labels, models, thirty_iterations()), 1);
  EXPECT_EQ(det[0][0].R, before);
}

TEST(Icp, ConfigKeysAreReadAndChecked) {
  const kg::model::Config c =
      kg::model::parse_config("", "<t>", {"eval.icp_iterations=20", "eval.icp_max_distance=0.03"});
  const IcpOptions o = icp_options(c);
  EXPECT_EQ(o.iterations, 20);
  EXPECT_DOUBLE_EQ(o.max_distance, 0.03);
  EXPECT_EQ(icp_options(kg::model::Config{}).iterations, 0) << "the paper's pipeline has no refinement";
  EXPECT_NE(kg::test::error_message([] {
              kg::model::parse_config("", "<t>", {"eval.icp_iterations=-1"});
            }).find("eval.icp_iterations"),
            std::string::npos);
  EXPECT_NE(kg::test::error_message([] {
              kg::model::parse_config("", "<t>", {"eval.icp_max_distance=0.001"});
            }).find("eval.icp_max_distance"),
            std::string::npos);
}

namespace {

// Mean ADD-S (metres) of BOP rows against the split's ground truth.
double mean_adds(const std::vector<BopEstimate>& rows, const DatasetGt& gt, const ModelSet& models) {
  double sum = 0;
  int n = 0;
  for (const BopEstimate& e : rows) {
    const long i = gt.find(e.scene_id, e.im_id);
    if (i < 0) continue;
    for (const GtObject& o : gt.gt[static_cast<size_t>(i)].objects) {
      if (o.class_id != e.obj_id) continue;
      sum += pose_adds(models.at(e.obj_id), o.pose, to_pose(e));
      ++n;
    }
  }
  EXPECT_GT(n, 0);
  return sum / std::max(1, n);
}

}  // namespace

TEST(Icp, TheBaselineRefinedOnRenderedDepthLiesOnTheSurfaces) {
  // Rendered frames of the generator (12 objects at 160 x 120): the centroid of an object's visible pixels
  // lies in front of its centre and the identity is any rotation; ICP on the same pixels brings the model
  // onto the surface seen, which ADD-S measures.
  kg::test::TempDir dir("icp_baseline");
  kg::data::synth::SynthOptions o;
  o.out = dir.path / "root";
  o.sequences = 4;
  o.frames = 1;
  o.seed = 3;
  o.width = 160;
  o.height = 120;
  o.classes = {1, 2, 13, 15};
  o.objects_per_frame = 3;
  o.test_sequences = 4;
  o.threads = 2;
  kg::data::synth::generate_dataset(o);
  const DatasetGt gt = load_dataset_gt(o.out, "keyframe");
  const ModelSet models = load_model_set(o.out, gt_class_ids(gt));
  const std::vector<BopEstimate> plain = centroid_baseline(o.out, "keyframe");
  const std::vector<BopEstimate> refined = centroid_baseline(o.out, "keyframe", thirty_iterations());
  ASSERT_EQ(plain.size(), refined.size());
  ASSERT_GE(plain.size(), 10u);
  const double before = mean_adds(plain, gt, models), after = mean_adds(refined, gt, models);
  EXPECT_LT(after, 0.7 * before) << "mean ADD-S " << before << " m -> " << after << " m";
}

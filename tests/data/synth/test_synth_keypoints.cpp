// SIFT-FPS keypoints: on the surface, spread, reproducible; FPS and corners; the fallback path.
#include <gtest/gtest.h>

#include "core/check.h"

#include "data/object_models.h"
#include "data/synth/keypoints.h"
#include "data/synth/mesh_io.h"
#include "data/synth/ycb_objects.h"
#include "synth_test_util.h"

namespace {

using namespace kg::data;
using namespace kg::data::synth;

double min_pairwise(const Points3& p) {
  double m = 1e30;
  for (Eigen::Index i = 0; i < p.rows(); ++i)
    for (Eigen::Index j = i + 1; j < p.rows(); ++j) m = std::min(m, (p.row(i) - p.row(j)).norm());
  return m;
}

/// Keypoint spread requirement: every pair at least this fraction of the model diameter apart.
constexpr double kMinSpreadFraction = 0.1;

TEST(SynthKeypoints, SiftFpsKeypointsLieOnTheSurfaceAndAreSpread) {
  KeypointOptions opt;
  for (int c : {2, 10, 14, 15, 19}) {  // box, banana, mug, drill, clamp
    const TexturedMesh m = make_ycb_object(c, 512);
    const KeypointResult r = compute_keypoints(m, opt);
    EXPECT_EQ(r.method, "sift-fps") << c;
    EXPECT_GE(r.detections, opt.min_detections) << c;
    EXPECT_EQ(r.views_used, 9);
    ASSERT_EQ(r.keypoints.rows(), 8);
    for (Eigen::Index i = 0; i < 8; ++i)
      EXPECT_LT(distance_to_surface(m, r.keypoints.row(i).transpose()), 1e-4)
          << "class " << c << " keypoint " << i;
    kg::Generator g(1);
    const double diameter = model_diameter(sample_surface_points(m, 800, g));
    EXPECT_GT(min_pairwise(r.keypoints), kMinSpreadFraction * diameter) << "class " << c;
  }
}

TEST(SynthKeypoints, ReproducibleForAFixedSeedAndSeedSensitive) {
  const TexturedMesh m = make_ycb_object(5, 512);
  KeypointOptions opt;
  const KeypointResult a = compute_keypoints(m, opt), b = compute_keypoints(m, opt);
  EXPECT_EQ(a.keypoints, b.keypoints);
  opt.seed = 12345;
  const KeypointResult c = compute_keypoints(m, opt);
  EXPECT_NE(a.keypoints, c.keypoints);
}

TEST(SynthKeypoints, FallsBackToSurfaceFpsWhenSiftFindsTooFew) {
  const TexturedMesh m = make_ycb_object(21, 128);  // plain red foam brick
  KeypointOptions opt;
  opt.min_detections = 100000;
  const KeypointResult r = compute_keypoints(m, opt);
  EXPECT_EQ(r.method, "surface-fps");
  for (Eigen::Index i = 0; i < 8; ++i)
    EXPECT_LT(distance_to_surface(m, r.keypoints.row(i).transpose()), 1e-5);
  // FPS on a box surface reaches near the corners: well spread.
  EXPECT_GT(min_pairwise(r.keypoints), 0.3 * 0.1031);  // diagonal of 5 × 7.5 × 5 cm
}

TEST(SynthKeypoints, FarthestPointSamplingAndCorners) {
  Points3 p(5, 3);
  p << 0, 0, 0, 1, 0, 0, 0.1, 0, 0, 0.5, 0, 0, 0.9, 0, 0;
  EXPECT_EQ(farthest_point_sampling(p, 3, 0), (std::vector<int>{0, 1, 3}));
  EXPECT_THROW(farthest_point_sampling(p, 6, 0), kg::Error);
  EXPECT_THROW(farthest_point_sampling(p, 2, 5), kg::Error);
  const TexturedMesh brick = make_ycb_object(21, 64);
  const Points3 c = bbox_corners(brick);
  ASSERT_EQ(c.rows(), 8);
  EXPECT_NEAR(c(0, 0), -0.025, 1e-6);
  EXPECT_NEAR(c(0, 1), -0.0375, 1e-6);
  EXPECT_NEAR(c(1, 2), 0.025, 1e-6);   // (minx, miny, maxz)
  EXPECT_NEAR(c(2, 1), 0.0375, 1e-6);  // (minx, maxy, minz)
  EXPECT_NEAR(c(4, 0), 0.025, 1e-6);   // (maxx, miny, minz)
  EXPECT_NEAR(c(7, 0) + c(7, 1) + c(7, 2), 0.0875, 1e-6);
}

TEST(SynthKeypoints, ProgramWritesFilesForAMesh) {
  const auto dir = kg::synth_test::fresh_dir("kp_prog");
  write_textured_obj(dir / "my_part", make_ycb_object(3, 256));
  const auto r = kg::synth_test::run_program(
      "kgpose_keypoints",
      "--mesh " + (dir / "my_part" / "textured.obj").string() + " --out " + (dir / "kps").string());
  ASSERT_EQ(r.code, 0) << r.output;
  const Points3 kps = read_xyz_file(dir / "kps" / "my_part_8_kps.txt", 8);
  const Points3 corners = read_xyz_file(dir / "kps" / "my_part_corners.txt", 8);
  EXPECT_NEAR(corners(7, 2), 0.0875, 1e-6);  // sugar box is 17.5 cm tall, centred
  EXPECT_LE(kps.cwiseAbs().maxCoeff(), 0.0875 + 1e-6);
  EXPECT_NE(r.output.find("sift-fps"), std::string::npos) << r.output;
}

}  // namespace

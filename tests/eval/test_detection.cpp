// eval/detection.h: DetectedPose <-> Pose, row-major, fields other than the pose untouched.
#include <gtest/gtest.h>

#include "eval/detection.h"

namespace kg::eval {
namespace {

TEST(Detection, PoseOfReadsRowMajorAndSetPoseWritesItBack) {
  nn::kgpose::DetectedPose d;
  d.cls = 7;
  d.score = 0.25;
  d.num_points = 40;
  for (int i = 0; i < 9; ++i) d.R[static_cast<size_t>(i)] = i + 1;  // rows (1 2 3) (4 5 6) (7 8 9)
  d.t = {0.1, -0.2, 0.9};
  const Pose p = pose_of(d);
  EXPECT_EQ(p.R(0, 1), 2);
  EXPECT_EQ(p.R(1, 0), 4);
  EXPECT_EQ(p.R(2, 2), 9);
  EXPECT_EQ(p.t(1), -0.2);

  Pose q;
  q.R << 0, -1, 0, 1, 0, 0, 0, 0, 1;
  q.t << 0.5, 0.25, 1.5;
  set_pose(d, q);
  EXPECT_EQ(d.R[1], -1);
  EXPECT_EQ(d.R[3], 1);
  EXPECT_EQ(d.t[2], 1.5);
  EXPECT_EQ(d.cls, 7);
  EXPECT_EQ(d.score, 0.25);
  EXPECT_EQ(d.num_points, 40);
  EXPECT_TRUE(pose_of(d).R.isApprox(q.R, 0));
}

}  // namespace
}  // namespace kg::eval

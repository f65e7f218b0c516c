// kgpose_keypoints refuses a negative --min-detections and a non-positive --scale (issue 28, silent 5): both
// were accepted and gave keypoints from the fallback path or a model of zero size without a word.
#include <gtest/gtest.h>

#include <string>

#include "synth_test_util.h"

namespace {

using kg::synth_test::run_program;

TEST(ReliabilityKeypoints, NegativeMinDetectionsAndBadScaleAreNamed) {
  auto r = run_program("kgpose_keypoints", "--mesh /nonexistent/x.obj --min-detections -1");
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_NE(r.output.find("--min-detections: expected >= 0, got -1"), std::string::npos) << r.output;
  r = run_program("kgpose_keypoints", "--mesh /nonexistent/x.obj --scale 0");
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_NE(r.output.find("--scale: expected a factor > 0"), std::string::npos) << r.output;
  // Valid values reach the mesh (and fail there, naming it).
  r = run_program("kgpose_keypoints", "--mesh /nonexistent/x.obj --min-detections 0 --scale 0.001");
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_NE(r.output.find("x.obj"), std::string::npos) << r.output;
}

}  // namespace

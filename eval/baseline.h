// The trivial reference method of the learning benchmark: per object, translation = centroid of the
// back-projected depth pixels of its segment, rotation = identity. It uses the ground-truth label image as
// its segmentation (an oracle), so it measures how far geometry alone gets without learning anything.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "eval/bop_csv.h"
#include "eval/icp.h"

namespace kg::eval {

/// Predictions of the centroid baseline for every frame of `split` under `root`, one row per class present in
/// the frame's label image (with at least one pixel of valid depth), score 1, time = seconds spent on the
/// image. With icp.iterations > 0 each pose is then refined by ICP on the segment's pixels (refine_icp, from
/// the identity at the centroid; the model points ROOT/models/<class>/points.xyz): geometry alone with the
/// same refinement the network's poses may get. Throws kg::Error naming the missing file or split.
std::vector<BopEstimate> centroid_baseline(const std::filesystem::path& root, const std::string& split,
                                           const IcpOptions& icp = {});

}  // namespace kg::eval

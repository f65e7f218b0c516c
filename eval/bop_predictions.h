// Bridges BOP results rows and a DatasetGt: grouping rows per split frame, the split's reader options, and
// the ground truth written as BOP rows (for the --gt self-check).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "eval/bop_csv.h"
#include "eval/dataset_gt.h"

namespace kg::eval {

struct GroupedPredictions {
  /// per_frame[i]: the predictions for gt.frames[i] (metres), one per (frame, object): the highest score
  /// wins.
  std::vector<std::vector<PosePrediction>> per_frame;
  int64_t rows = 0;                 // rows read
  int64_t lower_score_dropped = 0;  // extra rows of an (image, object) with a lower score than the kept one
  int64_t not_in_gt = 0;     // kept rows whose object is not in the image's ground truth (ignored by scoring)
  int64_t timed_images = 0;  // images whose time is not -1
  double mean_time = -1;     // mean per-image time over the timed images (s), -1 if none
};

/// Groups rows by frame. Throws kg::Error with the row's line when its image is not in `gt` (parse with
/// read_options(gt) to catch that while reading).
GroupedPredictions group_predictions(const std::vector<BopEstimate>& rows, const DatasetGt& gt);

/// Reader options that accept only images of the split (scene_id = sequence, im_id = frame). The options
/// refer to `gt`, which must outlive them.
BopReadOptions read_options(const DatasetGt& gt, const std::string& split_name);

/// The ground truth as BOP rows: score 1, t in mm, time -1.
std::vector<BopEstimate> gt_as_bop(const DatasetGt& gt);

}  // namespace kg::eval

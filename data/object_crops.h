// Ground-truth object crops: each instance's own points under its ground-truth mask, every valid pixel of it
// (not the N sampled of the frame), as the object-level encoder's side stream trains on (train.object_crops;
// docs/decisions.md "Object crops"). The crops are extracted once from a split and sampled each step.
#pragma once

#include <cstdint>
#include <vector>

#include "core/random.h"
#include "data/ycb_video.h"

namespace kg::data {

/// One object instance of one frame.
struct ObjectCrop {
  int64_t cls = 0;
  float R[9] = {};            ///< object -> camera rotation, row-major
  float t[3] = {};            ///< translation, metres
  std::vector<float> points;  ///< (P, 9) as Sample::points: xyz (m), rgb (/255), normal
  int64_t size() const { return static_cast<int64_t>(points.size() / 9); }
};

struct ObjectCropOptions {
  int64_t max_points = 512;  ///< a larger mask keeps a random subset of this many pixels
  int64_t min_points = 16;   ///< instances with fewer valid pixels are left out
};

/// The crops of every instance of every frame of ds, preprocessed as ds does (scale, normals) but without
/// augmentation or hole filling, every pixel with measured depth kept. A pixel belongs to instance i when its
/// label is cls_indexes[i]; a class twice in a frame gives no crop (its mask holds both objects). Frames are
/// processed in parallel; the result depends only on (ds, opt, seed). Throws kg::Error naming the file of a
/// bad frame.
std::vector<ObjectCrop> extract_object_crops(const YcbVideoDataset& ds, const ObjectCropOptions& opt,
                                             uint64_t seed);

/// K crops drawn uniformly with replacement, M points each (a crop with fewer points repeats them; the
/// max-pool of the encoder does not see a repeat). cut > 0 (a fraction < 1): every other crop on average
/// loses a random share in [0, cut) of its points from one side, beyond a line of random direction in the
/// image plane (x, y of the camera frame) — an object partly missed by a predicted segment, as the encoder
/// meets at inference. cut = 0 draws the same crops and points as before the option.
struct CropBatch {
  int64_t K = 0, M = 0;
  std::vector<float> points;    ///< (K, M, 9)
  std::vector<int64_t> labels;  ///< (K, M): every point the crop's class
  std::vector<int64_t> cls;     ///< (K)
  std::vector<float> R;         ///< (K, 3, 3)
  std::vector<float> t;         ///< (K, 3)
};
/// Throws kg::Error when crops is empty or K, M < 1.
CropBatch sample_object_crops(const std::vector<ObjectCrop>& crops, int64_t K, int64_t M, Generator& gen,
                              double cut = 0.0);

}  // namespace kg::data

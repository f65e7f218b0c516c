// The training loss of one batch: the network's outputs and the batch's targets -> LossInputs (the selected
// rotation of every object instance, its ground truth and model points) -> compute_losses (train/losses.h).
// Does not run the network or the optimiser (train/trainer.h does).
#pragma once

#include <cstdint>
#include <map>
#include <vector>

#include "core/tensor.h"
#include "data/object_crops.h"
#include "data/object_models.h"
#include "data/ycb_video.h"
#include "model/batch_tensors.h"
#include "model/config.h"
#include "nn/kgpose/kgpose_net.h"
#include "train/losses.h"

namespace kg::train {

/// The fixed per-class subsample of model points the rotation loss uses (design.md: "a fixed subsample of
/// model points"). Class c's subsample is drawn once with Generator::derive(seed, {c}), so it depends only on
/// (seed, c, the model file) and not on the order in which classes are added.
class ModelPointTable {
 public:
  /// num_points >= 1 points per class. Throws kg::Error otherwise.
  ModelPointTable(int64_t num_points, uint64_t seed);

  /// Draws the subsample of class cls (>= 1) from its model points (M, 3), in metres: num_points distinct
  /// points when M >= num_points (partial Fisher-Yates), else every point once and the rest drawn with
  /// replacement. Replaces an earlier entry of cls. Throws kg::Error on cls < 1 or M = 0.
  void add(int64_t cls, const data::Points3& points);
  bool has(int64_t cls) const { return points_.count(cls) > 0; }
  /// (num_points, 3) f32 of class cls; throws kg::Error naming the class when it was never added.
  const Tensor& points(int64_t cls) const;
  /// The classes added, ascending.
  std::vector<int64_t> classes() const;
  int64_t num_points() const { return num_points_; }

 private:
  int64_t num_points_;
  uint64_t seed_;
  std::map<int64_t, Tensor> points_;
};

/// The table of every class 1 .. num_classes-1 whose models/<class>/points.xyz exists under the dataset's
/// root (cfg: data.n_model_points points, drawn from `seed`). Loads the models through ds.model(); throws
/// kg::Error naming the file of a malformed model.
ModelPointTable model_point_table(const data::YcbVideoDataset& ds, int64_t num_classes, int64_t num_points,
                                  uint64_t seed);

/// LossInputs of a batch. For every instance slot (b, i) with cls_ids[b, i] = c > 0 whose class has points in
/// the labels of sample b, nn::kgpose::select_object_pose(out.R, out.t, labels, b, c) chooses the rotation
/// candidate (gradients reach that candidate only), R_gt = RTs[b, i, :, :3], the model points are table's
/// subsample of c and symmetric = c in symmetric_ids. Slots whose class has no labelled point are skipped
/// (the object was not sampled). t_target = targets.point_t, the keypoint targets are targets.kp_offsets.
/// Targets are converted to the outputs' dtype. Throws kg::Error when a class met has no model points in
/// `table` (naming the class) or the shapes of outputs and targets disagree.
/// rot_candidates > 1 (train.rot_candidates; not in the paper) adds, after each object's selected row, up to
/// rot_candidates - 1 more rows with the same ground truth: the rotations of the object's labelled points at
/// evenly spaced positions of its point list (other than the selected point), so the rotation loss (a mean
/// over rows) trains more than one candidate per object and step.
LossInputs make_loss_inputs(const nn::kgpose::KGposeOutputs& out, const model::BatchTargets& targets,
                            const ModelPointTable& table, const std::vector<int64_t>& symmetric_ids,
                            int64_t rot_candidates = 1);

/// make_loss_inputs + compute_losses with loss_weights(cfg.train, epoch) (the delta schedule by epoch).
LossTerms pose_losses(const nn::kgpose::KGposeOutputs& out, const model::BatchTargets& targets,
                      const ModelPointTable& table, const model::Config& cfg, int64_t epoch);

/// The pose loss of ground-truth object crops (train.object_crops): the object encoder on the crops (each a
/// sample of one segment), ADD (ADD-S for symmetric_ids) of its rotation on table's model points, plus, when
/// the encoder gives a translation, mu times the mean L1 (summed over x, y, z) of its translation error.
/// terms gets "crop_rot" and, with the translation, "crop_t". Throws kg::Error when a crop's class has no
/// model points in table.
Tensor object_crop_loss(const nn::kgpose::ObjectPoseEncoder& encoder, const data::CropBatch& crops,
                        const ModelPointTable& table, const std::vector<int64_t>& symmetric_ids, double mu,
                        std::map<std::string, double>& terms);

}  // namespace kg::train

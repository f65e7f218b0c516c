// Diagnostic: how hard each weighted loss term pulls on each part of the network (train.grad_norm_every).
// On the chosen steps the trainer backpropagates every weighted term on its own (retaining the graph) and
// records the L2 norm of its gradient over each parameter group, before the step's usual backward. This is
// how one sees, for example, whether the segmentation term drowns the keypoint terms in the shared features —
// a question the loss values alone do not answer. It costs five extra backward passes on those steps.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "train/losses.h"
#include "train/optimizer.h"

namespace kg::train {

/// The parameter group of a KGposeNet parameter name: "rgb" (cnn.*), "points" (rndla.*), "seg_head",
/// "kp_head", "pose_branch" (kp_graph, local_graph, rot_head, trans_head, object_encoder) or "fusion"
/// (everything else: the fusion stages, skips and the final RGB-D projection).
std::string parameter_group(const std::string& name);

/// term ("seg", "kp", "geom", "rot", "t": each times its weight in `w`, as it enters the total) -> group ->
/// gradient L2 norm; the group "trunk" is rgb + points + fusion together. Leaves every parameter's .grad
/// cleared. A term without a graph (no object in the batch: rot and t are constants) is left out.
std::map<std::string, std::map<std::string, double>> term_gradient_norms(
    const LossTerms& terms, const LossWeights& w, const std::vector<NamedParameter>& params);

}  // namespace kg::train

// A data::Batch (plain buffers) as the tensors of the network's inputs and of the training targets.
#pragma once

#include <cstdint>

#include "data/sample.h"
#include "nn/kgpose/kgpose_net.h"

namespace kg::model {

/// Ground truth of a batch, in the layouts the losses take. I = max instance slots per sample.
struct BatchTargets {
  Tensor labels;        // (B, N) i64, 0 = background
  Tensor kp_offsets;    // (B, K, N, 3) f32: point − keypoint for object points, 0 elsewhere
  Tensor point_R;       // (B, N, 3, 3) f32: rotation of each point's object (0 for background)
  Tensor point_t;       // (B, N, 3) f32: translation of each point's object (0 for background)
  Tensor RTs;           // (B, I, 3, 4) f32: object -> camera [R|t] per instance slot
  Tensor cls_ids;       // (B, I) i64: class of each slot, 0 in padding
  Tensor inst_idx;      // (B, N) i64: instance slot of each point, −1 for background
  Tensor pixel_labels;  // (B, H·W) i64: class id of every pixel (the label image), undefined without one
};

struct BatchTensors {
  nn::kgpose::KGposeInputs inputs;  // inputs.labels = targets.labels
  BatchTargets targets;
};

/// Copies (never aliases) the batch's buffers into tensors. Throws kg::Error naming the field when a buffer's
/// size does not match the batch's B, N, H, W and table shapes.
BatchTensors batch_to_tensors(const data::Batch& batch);

}  // namespace kg::model

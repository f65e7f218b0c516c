// Precise BatchNorm: re-estimating the running statistics of a trained network from a number of batches.
//
// The running statistics a network is evaluated with are an exponential average of the last training
// batches. RandLA-Net's batch norms as FFB6D ports them use momentum 0.99 (PyTorch convention), so its
// running statistics are essentially those of the very last batch of 4 frames: a checkpoint's evaluation then
// depends on which frames happened to come last (2026-12-20: 14 vs 43 missed objects of 284 for checkpoints
// 100 steps apart). Recalibration replaces them by the plain average over many batches.
#pragma once

#include <cstdint>
#include <string>

#include "model/config.h"
#include "nn/kgpose/kgpose_net.h"

namespace kg::model {

struct PreciseBnResult {
  int64_t batches = 0;  // batches the statistics were averaged over
  int64_t frames = 0;
  int64_t skipped = 0;  // frames that could not be loaded (skipped, as the training loader does)
  double seconds = 0;
};

/// Runs `batches` batches of cfg.train.batch_size frames of `split` (no augmentation; frames drawn without
/// replacement by Generator(seed), wrapping around a small split) through the network in training mode
/// without autograd and with dropout off (the statistics inference will see), the pose branch on ground-truth
/// labels as in training, with every batch norm's momentum set to 1 / (k + 1) for batch k: afterwards every
/// running mean / variance is the average of the per-batch statistics. Parameters are not touched; the
/// network's train/eval mode is restored; no other randomness is drawn; batch norms use local statistics even
/// when a data-parallel stat reducer is installed (no collectives). Throws kg::Error when batches < 1, the
/// split cannot be read or none of its frames loads.
PreciseBnResult recalibrate_batch_norm(nn::kgpose::KGposeNet& net, const Config& cfg,
                                       const std::string& split, int64_t batches, uint64_t seed);

}  // namespace kg::model

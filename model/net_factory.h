// Building the network, and the dataset options, from a training config; restoring a trained model from a
// checkpoint directory. Shared by kgpose_train, kgpose_eval and kgpose_infer.
#pragma once

#include <filesystem>
#include <memory>

#include "core/random.h"
#include "data/ycb_video.h"
#include "model/config.h"
#include "nn/kgpose/kgpose_net.h"

namespace kg::model {

/// The network config of a training config (model.* keys, data.n_points / image size / n_classes).
nn::kgpose::KGposeConfig net_config(const Config& cfg);

/// Dataset options of a config for `split` (root, input scale, points, neighbour k from the model's
/// randla k, augmentation only when `training` and data.augment).
data::DatasetOptions dataset_options(const Config& cfg, const std::string& split, bool training);

/// Points cfg at the dataset `root` in that root's own layout: data.kind becomes "bop" for a BOP root
/// (data::is_bop_root) and "ycb" for another root of a "bop" config; on such a switch the split names follow
/// (YCB's train -> train_pbr and keyframe / test / val -> test, and back: train_pbr / train_real -> train,
/// test -> keyframe), so that a model trained on one layout is scored on the other. kgpose_eval --dataset
/// and the Python module's evaluate use it.
void use_dataset_root(Config& cfg, const std::string& root);

/// The model keypoints (num_classes, num_keypoints, 3) f32 of every class the dataset has models for (row 0
/// and classes without a keypoint file are zero). Throws kg::Error naming the file of a malformed keypoint
/// file.
Tensor model_keypoints_tensor(const data::YcbVideoDataset& ds, int64_t num_classes, int64_t num_keypoints);

/// A fresh network for `cfg` (weights from gen; the backbone file when model.pretrained_resnet is set).
std::shared_ptr<nn::kgpose::KGposeNet> make_net(const Config& cfg, Generator& gen);

/// A trained model: the config stored in the checkpoint's state.json (with `overrides` applied) and the
/// network with its weights and model keypoints, in eval mode. Throws kg::Error naming the directory when it
/// is not a complete checkpoint or its weights do not match the config's network.
struct LoadedModel {
  Config config;
  std::shared_ptr<nn::kgpose::KGposeNet> net;
  int64_t step = 0, epoch = 0;
};
LoadedModel load_model(const std::filesystem::path& checkpoint_dir,
                       const std::vector<std::string>& overrides = {});

/// Stream keys of Generator::derive(train.seed, {key, ...}).
inline constexpr uint64_t kInitStream = 1, kDataStream = 2, kDropoutStream = 3, kPreciseBnStream = 4,
                          kCropStream = 5;

/// The network a run of `cfg` starts from (seeded from stream kInitStream of train.seed) with the model
/// keypoints of `ds`. The trainer and untrained_model both build it here, so the two cannot drift apart.
std::shared_ptr<nn::kgpose::KGposeNet> initial_network(const Config& cfg, const data::YcbVideoDataset& ds);

/// The network a training run of `cfg` starts from, in eval mode: make_net seeded as the trainer seeds it
/// (stream kInitStream of train.seed; with model.pretrained_resnet, the ImageNet backbone it names) and the
/// model keypoints of the training split (data.root / data.train_split). What a trained model is compared
/// with (kgpose_eval --untrained). Step and epoch are 0. Throws kg::Error naming a missing dataset file.
LoadedModel untrained_model(const Config& cfg);

}  // namespace kg::model

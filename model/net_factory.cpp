#include "model/net_factory.h"

#include <cmath>

#include "core/autograd/grad_mode.h"
#include "core/check.h"
#include "data/bop_dataset.h"
#include "model/checkpoint.h"

namespace kg::model {

nn::kgpose::KGposeConfig net_config(const Config& cfg) {
  const ModelConfig& m = cfg.model;
  nn::kgpose::KGposeConfig n;
  n.num_classes = m.n_classes;
  n.num_keypoints = m.n_keypoints;
  n.num_points = cfg.data.n_points;
  n.image_height = cfg.data.image_height;
  n.image_width = cfg.data.image_width;
  n.rgb_width_mult = m.rgb_width_mult;
  n.rgb_drop_1 = m.rgb_drop_1;
  n.rgb_drop_2 = m.rgb_drop_2;
  n.pretrained_backbone = m.pretrained_resnet;
  n.randla.num_points = cfg.data.n_points;
  n.randla.k_n = m.randla_k;
  n.randla.d_out = m.randla_d_out;
  n.randla.sub_sampling_ratio.assign(4, m.randla_sub_ratio);
  KG_CHECK(m.ds_rgbd_channels.size() == 4 && m.up_rgbd_channels.size() == 3,
           "model.ds_rgbd_channels / model.up_rgbd_channels: expected 4 and 3 widths, got ",
           m.ds_rgbd_channels.size(), " and ", m.up_rgbd_channels.size());
  for (size_t i = 0; i < 4; ++i) n.ds_rgbd_channels[i] = m.ds_rgbd_channels[i];
  for (size_t j = 0; j < 3; ++j) n.up_rgbd_channels[j] = m.up_rgbd_channels[j];
  n.final_rgbd_channels = m.final_rgbd_channels;
  n.attention_reduction = m.attention_reduction;
  n.attention_spatial_kernel = m.attention_spatial_kernel;
  n.short_skips = m.short_skips;
  n.long_skips = m.long_skips;
  n.bn_momentum = m.bn_momentum;
  n.seg_hidden = m.seg_hidden;
  n.kp_hidden = m.kp_hidden;
  n.kp_graph_channels = m.kp_graph_channels;
  n.graph_width = m.graph_width;
  n.graph_layers = m.graph_layers;
  n.graph_k = m.graph_k;
  n.graph_sparse_ratio = m.randla_sub_ratio;
  n.graph_out = m.graph_out;
  n.pool_background = m.pool_background;
  n.rot_hidden = m.rot_hidden;
  n.trans_hidden = m.trans_hidden;
  n.object_encoder = m.object_encoder;
  n.object_translation = m.object_translation;
  n.object_inplane_augment = m.object_inplane_augment;
  n.object_outlier_factor = m.object_outlier_factor;
  n.object_dense = m.object_dense;
  n.object_normals = m.object_normals;
  n.pixel_seg_head = m.pixel_seg_head;
  return n;
}

data::DatasetOptions dataset_options(const Config& cfg, const std::string& split, bool training) {
  const DataConfig& d = cfg.data;
  KG_CHECK(!d.root.empty(), "data.root: the dataset root is not set (use --set data.root=DIR)");
  KG_CHECK(d.rgb_normalization == "imagenet",
           "data.rgb_normalization: only 'imagenet' is implemented by the data ", "pipeline, got '",
           d.rgb_normalization, "'");
  data::DatasetOptions o;
  o.root = d.root;
  o.split = split;
  o.bop = d.kind == "bop";
  for (size_t k = 0; k < d.bop_obj_ids.size() && k < o.bop_obj_ids.size(); ++k)
    o.bop_obj_ids[k] = static_cast<int>(d.bop_obj_ids[k]);
  o.input_scale = d.input_scale;
  // The frames on disk are the network size divided by the scale (YCB: 640x480 at scale 0.25 -> 160x120).
  o.image_size = {static_cast<int>(std::lround(static_cast<double>(d.image_width) / d.input_scale)),
                  static_cast<int>(std::lround(static_cast<double>(d.image_height) / d.input_scale))};
  o.num_points = d.n_points;
  o.neighbours.k = static_cast<int>(cfg.model.randla_k);
  o.neighbours.sub_ratio = static_cast<int>(cfg.model.randla_sub_ratio);
  o.augment = training && d.augment;
  o.dense_pixels = !training && !cfg.model.object_encoder.empty() && cfg.model.object_dense;
  return o;
}

void use_dataset_root(Config& cfg, const std::string& root) {
  cfg.data.root = root;
  const bool bop = data::is_bop_root(root), was_bop = cfg.data.kind == "bop";
  if (bop == was_bop) return;
  auto to_bop = [](std::string& split) {
    if (split == "train" || split == "trainval")
      split = "train_pbr";
    else if (split == "keyframe" || split == "test" || split == "val")
      split = "test";
  };
  auto to_ycb = [](std::string& split) {
    if (split == "train_pbr" || split == "train_real")
      split = "train";
    else if (split == "test")
      split = "keyframe";
  };
  for (std::string* s : {&cfg.data.train_split, &cfg.data.val_split, &cfg.eval.split})
    bop ? to_bop(*s) : to_ycb(*s);
  cfg.data.kind = bop ? "bop" : "ycb";
}

Tensor model_keypoints_tensor(const data::YcbVideoDataset& ds, int64_t num_classes, int64_t num_keypoints) {
  Tensor kps = zeros({num_classes, num_keypoints, 3});
  float* p = kps.data<float>();
  // The dataset's own file locations (ModelPaths defaults keypoint_dir to ROOT/keypoints); classes without a
  // keypoint file (a dataset with a subset of the classes) keep zeros.
  const data::ModelPaths& paths = ds.model_paths();
  for (int64_t c = 1; c < num_classes && c <= 21; ++c) {
    if (!std::filesystem::exists(paths.keypoints(static_cast<int>(c)))) continue;
    const data::Points3 k =
        data::read_xyz_file(paths.keypoints(static_cast<int>(c)), static_cast<int>(num_keypoints));
    for (int64_t i = 0; i < num_keypoints; ++i)
      for (int64_t d = 0; d < 3; ++d) p[(c * num_keypoints + i) * 3 + d] = static_cast<float>(k(i, d));
  }
  return kps;
}

std::shared_ptr<nn::kgpose::KGposeNet> make_net(const Config& cfg, Generator& gen) {
  return std::make_shared<nn::kgpose::KGposeNet>(net_config(cfg), gen);
}

LoadedModel load_model(const std::filesystem::path& dir, const std::vector<std::string>& overrides) {
  const Checkpoint ck = load_checkpoint(dir);
  check_finite_tensors(ck.model, (dir / "model.safetensors").string());
  LoadedModel out;
  out.config = parse_config(ck.state.config_yaml, (dir / "state.json").string() + " (config)", overrides);
  // The weights come from the checkpoint: do not read the ImageNet backbone file again.
  Config build = out.config;
  build.model.pretrained_resnet.clear();
  Generator gen(0);
  out.net = make_net(build, gen);
  try {
    out.net->load_state_dict(ck.model, /*strict=*/true);
  } catch (const Error& e) {
    KG_FAIL("checkpoint ", dir.string(), ": the weights do not match the config's network: ", e.what());
  }
  KG_CHECK(out.net->has_model_keypoints(), "checkpoint ", dir.string(),
           ": model_keypoints are all zero (was set_model_keypoints called before saving?)");
  out.net->eval();
  out.step = ck.state.step;
  out.epoch = ck.state.epoch;
  return out;
}

std::shared_ptr<nn::kgpose::KGposeNet> initial_network(const Config& cfg, const data::YcbVideoDataset& ds) {
  Generator init = Generator::derive(static_cast<uint64_t>(cfg.train.seed), {kInitStream});
  auto net = make_net(cfg, init);
  net->set_model_keypoints(model_keypoints_tensor(ds, cfg.model.n_classes, cfg.model.n_keypoints));
  return net;
}

LoadedModel untrained_model(const Config& cfg) {
  const data::YcbVideoDataset ds(dataset_options(cfg, cfg.data.train_split, /*training=*/false));
  LoadedModel m;
  m.config = cfg;
  m.net = initial_network(cfg, ds);
  m.net->eval();
  return m;
}

}  // namespace kg::model

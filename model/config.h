// The training/evaluation configuration: a typed schema with a default for every key, read from YAML
// (yaml-cpp), overridden with dotted `--set key=value` assignments and dumped back to YAML.
//
// Every key of every section is listed in config.cpp's field table (one line each: key, member, doc). A YAML
// file may set any subset; unknown keys, sections that are not model / data / train / eval, duplicate keys
// and values of the wrong type are errors that name the file, line and dotted key, e.g.
//   configs/x.yaml:7: train.lr: expected a number, got 'abc'
//   configs/x.yaml:9: train.lrr: unknown key (did you mean train.lr?)
// The defaults are the paper's setting (configs/ycb.yaml spells them out).
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace kg::model {

struct ModelConfig {
  // Defaults: the paper's network (nn::kgpose::KGposeConfig::paper()); configs/synthetic.yaml and tiny.yaml
  // spell out smaller widths. N, H and W come from data.n_points / image_height / image_width.
  int64_t n_classes = 22;  // segmentation classes including background (YCB: 21 objects + 1)
  int64_t n_keypoints = 8;
  std::string pretrained_resnet;  // converted ImageNet ResNet34 weights (.safetensors); empty: random init
  double rgb_width_mult = 1.0;    // scales every channel count of the ResNet34-PSP branch
  double rgb_drop_1 = 0.3;        // Dropout2d after the PSP module
  double rgb_drop_2 = 0.15;       // Dropout2d after the first two decoder stages
  std::vector<int64_t> randla_d_out = {32, 64, 128, 256};  // RandLA-Net widths (outputs 2x)
  int64_t randla_k = 16;         // k of RandLA-Net's xyz neighbour tables (and of the data pipeline)
  int64_t randla_sub_ratio = 4;  // points kept per level: N_{i+1} = N_i / ratio (also the sparse graph's)
  std::vector<int64_t> ds_rgbd_channels = {64, 128, 256, 512};  // RGB-D feature widths, 4 encoder stages
  std::vector<int64_t> up_rgbd_channels = {256, 128, 64};       // 3 decoder stages
  int64_t final_rgbd_channels = 128;                            // the RGB-D feature at all N points
  int64_t attention_reduction = 16;                             // CBAM channel-gate reduction
  int64_t attention_spatial_kernel = 7;                         // image spatial-gate kernel
  bool short_skips = true;                                      // attentional short skip connections
  bool long_skips = true;                                       // attentional long skip connections
  double bn_momentum = 0.1;                           // BatchNorms outside RandLA-Net (PyTorch convention)
  std::vector<int64_t> seg_hidden = {128, 128, 128};  // segmentation head hidden widths
  std::vector<int64_t> kp_hidden = {128, 128, 128};   // keypoint-offset head hidden widths
  int64_t kp_graph_channels = 64;                     // keypoint-graph embedding width
  int64_t graph_width = 64;                           // local graph embedding layer width
  int64_t graph_layers = 3;                           // local graph embedding layers L
  int64_t graph_k = 16;                               // k of the feature-space k-NN graphs
  int64_t graph_out = 128;                            // aggregated local graph feature width
  bool pool_background = false;                       // pool the background segment too
  std::vector<int64_t> rot_hidden = {128, 128};       // rotation head hidden widths
  std::vector<int64_t> trans_hidden = {128, 128};     // translation head hidden widths
  std::vector<int64_t>
      object_encoder;               // object-level rotation encoder widths; empty: the paper's rotation head
  bool object_translation = false;  // with object_encoder: its translation (segment mean + offset)
  bool object_inplane_augment =
      false;  // with object_encoder: turn each segment about its camera ray in training
  double object_outlier_factor = 0;  // with object_encoder: leave out points this many median distances away
  bool object_dense = false;         // with object_encoder: at inference, every pixel of a segment
  bool object_normals = true;        // with object_encoder: the normals among its input channels
  bool pixel_seg_head = false;       // a segmentation head on every pixel of the RGB branch (auxiliary loss)
};

struct DataConfig {
  // "ycb" (YCB-Video layout), "synthetic" (kgpose_synth output) or "bop" (a BOP-format root: the splits
  // are its folders, e.g. train_pbr and test)
  std::string kind = "ycb";
  std::string root;  // dataset root
  std::string train_split = "train";
  std::string val_split = "test";
  int64_t image_height = 480;  // network input size after input_scale
  int64_t image_width = 640;
  double input_scale = 1.0;  // resize factor applied to frames and intrinsics before sampling
  int64_t n_points = 12800;
  int64_t n_model_points = 500;  // fixed model-point subsample for the rotation loss
  double real_ratio = 0.2;       // share of real frames in a training epoch (rest synthetic; FFB6D 0.2)
  bool augment = true;
  std::string rgb_normalization = "imagenet";  // "imagenet" or "none" (FFB6D's raw 0-255)
  std::vector<int64_t> symmetric_ids = {13, 16, 19, 20, 21};
  // data.kind bop: entry k - 1 is the obj_id of class k (0: not in the dataset); BOP's YCB-V numbers its
  // objects as YCB's classes.
  std::vector<int64_t> bop_obj_ids = {1,  2,  3,  4,  5,  6,  7,  8,  9,  10, 11,
                                      12, 13, 14, 15, 16, 17, 18, 19, 20, 21};
  int64_t num_workers = 2;
  int64_t loader_nice =
      10;  // added to the loader threads' nice value (0..19; 0: the compute threads' priority)
};

/// Upper bound of train.precise_bn_batches and kgpose_eval --recalibrate-bn: the running statistics settle
/// within a few hundred batches; more only costs hours.
inline constexpr int64_t kMaxPreciseBnBatches = 10000;

struct TrainConfig {
  int64_t epochs = 40;
  int64_t batch_size = 4;  // the GLOBAL batch: under mpirun -np W every process takes batch_size / W
  bool sync_bn = true;     // MPI runs: BatchNorm statistics over the global batch (false: per process)
  std::string optimizer = "adamw";
  double lr = 1e-3;  // peak lr (one-cycle max_lr; the constant lr otherwise)
  double weight_decay = 1e-2;
  double beta1 = 0.9;  // overridden by momentum cycling when cycle_momentum
  double beta2 = 0.999;
  double eps = 1e-8;
  bool no_decay_bn_bias = true;        // no weight decay on BatchNorm and bias parameters
  std::string schedule = "one_cycle";  // "one_cycle" or "constant"
  double pct_start = 0.3;
  double div_factor = 25.0;
  double final_div_factor = 1e4;
  std::string anneal_strategy = "cos";
  bool cycle_momentum = true;
  double base_momentum = 0.85;
  double max_momentum = 0.95;
  double focal_gamma = 2.0;
  bool focal_detach_weight = false;  // FFB6D's variant: no gradient through (1 - p)^gamma
  double seg_class_balance =
      0;                      // focal-loss point weights (batch count of the point's class)^-p; 0: unweighted
  double alpha = 2.0;         // segmentation weight
  double beta = 1.0;          // keypoint-offset weight
  double gamma = 1.0;         // keypoint-geometry weight
  double mu = 2.0;            // translation weight inside the delta term
  double delta_first = 0.01;  // delta before delta_switch * epochs
  double delta_second = 1.0;  // delta after
  double delta_switch = 0.5;  // fraction of the epochs after which delta_second applies
  int64_t rot_candidates =
      1;  // rotation candidates per object in the rotation loss (1: the paper's selected one)
  double object_encoder_lr = 0;  // peak lr of model.object_encoder's parameters; 0: lr
  int64_t object_crops = 0;      // with model.object_encoder: ground-truth object crops per step (0: none)
  int64_t object_crop_points = 128;  // points of each crop
  double object_crop_cut = 0;        // every other crop loses up to this share of its points from one side
  double object_crop_weight = 1.0;   // weight of the crops' pose loss (rot + mu t)
  int64_t object_crop_pretrain_steps = 0;  // encoder-only crop steps before the network's first step
  int64_t object_crop_threads = 0;  // > 0: the crop stream on a thread of its own (this many compute threads)
                                    // beside the network's steps, instead of inside them
  double pixel_seg_weight = 1.0;    // with model.pixel_seg_head: weight of its focal loss over all pixels
  int64_t seed = 0;
  bool deterministic = false;      // single-threaded, bit-reproducible mode
  int64_t num_threads = 0;         // 0: all cores
  int64_t log_every = 10;          // steps between metrics.jsonl / TensorBoard records
  int64_t checkpoint_every = 0;    // steps between checkpoints; 0: at the end of every epoch
  int64_t keep_last = 3;           // step checkpoints kept (plus `best`)
  int64_t max_steps = 0;           // stop after this many steps; 0: no limit
  double max_minutes = 0.0;        // stop (with a checkpoint) after this wall time; 0: no limit
  int64_t precise_bn_batches = 0;  // before each validation, re-estimate BatchNorm statistics over N batches
  int64_t grad_norm_every =
      0;  // diagnostic: every N steps log each loss term's gradient norm per group; 0: off
};

struct EvalConfig {
  std::string split = "test";
  int64_t every_epochs = 1;  // evaluate every N epochs; 0: only at the end
  int64_t max_frames = 0;    // 0: the whole split
  int64_t batch_size = 1;
  double auc_max_threshold = 0.1;          // metres (the VOCap AUC range)
  std::string pose_solver = "regression";  // regression (the paper's) | keypoints (least-squares fit)
  int64_t icp_iterations =
      0;  // ICP refinement of each pose on its segment's depth points (eval/icp.h); 0: off
  double icp_max_distance = 0.02;  // metres: ICP pairs farther apart are never inliers
};

struct Config {
  ModelConfig model;
  DataConfig data;
  TrainConfig train;
  EvalConfig eval;
};

/// Reads a YAML file, then applies `overrides` ("key=value", in order), then validate_config(). Throws
/// kg::Error naming the file (and line) or the override and the key.
Config load_config(const std::filesystem::path& file, const std::vector<std::string>& overrides = {});
/// The same from text; `source` names it in errors. Starts from the defaults.
Config parse_config(const std::string& yaml_text, const std::string& source = "<config>",
                    const std::vector<std::string>& overrides = {});
/// Applies one dotted "section.key=value" assignment; the value is read as YAML ("[1, 2]" is a list).
void apply_override(Config& cfg, const std::string& assignment);
/// Range and choice checks (lr > 0, batch_size >= 1, known schedule, symmetric ids inside the classes, ...).
/// Throws kg::Error naming `source` (when not empty), the key and the allowed range.
void validate_config(const Config& cfg, const std::string& source = "");
/// The whole config as YAML with every key (and its doc as a comment); parse_config(config_to_yaml(c)) == c.
std::string config_to_yaml(const Config& cfg);
/// Every dotted key in schema order.
std::vector<std::string> config_keys();
bool operator==(const Config& a, const Config& b);

/// delta of the loss for a 0-based epoch: delta_first while epoch < delta_switch * epochs, else delta_second
/// (the paper: 0.01 for the first 20 of 40 epochs, then 1.0).
double loss_delta(const TrainConfig& t, int64_t epoch);

}  // namespace kg::model

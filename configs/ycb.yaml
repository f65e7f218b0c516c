# KGpose on YCB-Video, the paper's setting: 40 epochs, batch 4, AdamW + one-cycle, 12,800 points at 480x640,
# loss weights alpha=2, beta=1, gamma=1, mu=2, delta=0.01 for the first 20 epochs and 1.0 after.
# The paper does not give the learning rate or weight decay: lr is FFB6D's peak lr (1e-3), weight decay is
# torch.optim.AdamW's default (1e-2). Run: kgpose_train --config configs/ycb.yaml --set data.root=/path/YCB_Video_Dataset
model:
  n_classes: 22
  n_keypoints: 8
  pretrained_resnet: ""        # e.g. weights/resnet34_imagenet.safetensors (converted torchvision weights)
  rgb_width_mult: 1.0          # FFB6D's ResNet34-PSP widths
  rgb_drop_1: 0.3
  rgb_drop_2: 0.15
  randla_d_out: [32, 64, 128, 256]   # FFB6D's RandLA-Net for YCB
  randla_k: 16
  randla_sub_ratio: 4
  ds_rgbd_channels: [64, 128, 256, 512]
  up_rgbd_channels: [256, 128, 64]
  final_rgbd_channels: 128
  attention_reduction: 16
  attention_spatial_kernel: 7
  short_skips: true
  long_skips: true
  bn_momentum: 0.1
  seg_hidden: [128, 128, 128]
  kp_hidden: [128, 128, 128]
  kp_graph_channels: 64
  graph_width: 64
  graph_layers: 3
  graph_k: 16
  graph_out: 128
  pool_background: false
  rot_hidden: [128, 128]
  trans_hidden: [128, 128]
data:
  kind: ycb
  root: ""
  train_split: train
  val_split: test
  image_height: 480
  image_width: 640
  input_scale: 1.0
  n_points: 12800
  n_model_points: 500
  real_ratio: 0.2              # FFB6D: 20% real, 80% synthetic frames
  augment: true
  rgb_normalization: imagenet
  symmetric_ids: [13, 16, 19, 20, 21]
  num_workers: 2
  loader_nice: 10              # loader threads below the compute threads' priority (0: the same)
train:
  epochs: 40
  batch_size: 4
  optimizer: adamw
  lr: 0.001
  weight_decay: 0.01
  beta1: 0.9
  beta2: 0.999
  eps: 1.0e-8
  no_decay_bn_bias: true
  schedule: one_cycle
  pct_start: 0.3
  div_factor: 25.0
  final_div_factor: 10000.0
  anneal_strategy: cos
  cycle_momentum: true
  base_momentum: 0.85
  max_momentum: 0.95
  focal_gamma: 2.0
  focal_detach_weight: false   # true: FFB6D's implementation (no gradient through the (1-p)^gamma factor)
  alpha: 2.0
  beta: 1.0
  gamma: 1.0
  mu: 2.0
  delta_first: 0.01
  delta_second: 1.0
  delta_switch: 0.5
  rot_candidates: 1            # the paper: the rotation loss trains the selected candidate only
  seed: 0
  deterministic: false
  num_threads: 0
  log_every: 20
  checkpoint_every: 0          # every epoch end
  keep_last: 3
  max_steps: 0
  max_minutes: 0
eval:
  split: test
  every_epochs: 1
  max_frames: 0
  batch_size: 1
  auc_max_threshold: 0.1

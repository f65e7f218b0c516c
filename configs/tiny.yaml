# For tests: a few synthetic frames at 80x64 with 1,024 points (the fewest for RandLA k = 16 at 4 levels), a handful of steps, deterministic.
model:
  rgb_width_mult: 0.125
  randla_d_out: [8, 16, 32, 64]
  ds_rgbd_channels: [16, 32, 64, 128]
  up_rgbd_channels: [64, 32, 16]
  final_rgbd_channels: 32
  attention_reduction: 2          # keeps >= 4 hidden units in the narrowest CBAM gates
  seg_hidden: [32, 32]
  kp_hidden: [32, 32]
  kp_graph_channels: 16
  graph_width: 16
  graph_layers: 1
  graph_k: 8
  graph_out: 32
  rot_hidden: [32, 32]
  trans_hidden: [32, 32]
data:
  kind: synthetic
  root: ""                     # set by the test (--set data.root=...)
  image_height: 64
  image_width: 80
  n_points: 1024
  n_model_points: 64
  real_ratio: 0.0
  augment: false
  num_workers: 0
train:
  epochs: 2
  batch_size: 2
  lr: 0.005
  seed: 1
  deterministic: true
  num_threads: 1
  log_every: 1
  checkpoint_every: 2
  keep_last: 2
eval:
  split: val
  every_epochs: 1
  max_frames: 4

# The learning test (tests/train/test_trainer_learning.cpp): the tiny network of configs/tiny.yaml overfits the
# 4 training frames of the test dataset (80x64, 1,024 points) and is then scored on those same frames.
model:
  rgb_width_mult: 0.125
  randla_d_out: [8, 16, 32, 64]
  ds_rgbd_channels: [16, 32, 64, 128]
  up_rgbd_channels: [64, 32, 16]
  final_rgbd_channels: 32
  attention_reduction: 2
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
  augment: false
  num_workers: 1
train:
  epochs: 40                   # 80 steps: 2 per epoch on 4 frames at batch 2
  batch_size: 2
  lr: 0.01
  pct_start: 0.2
  delta_switch: 0.3
  seed: 1
  deterministic: true
  log_every: 5
  checkpoint_every: 0
  keep_last: 1
eval:
  split: train                 # the frames it was trained on
  every_epochs: 0              # only after the last epoch
  max_frames: 4

# For tests: a few synthetic frames at 80x64 with 512 points, a handful of steps, deterministic.
model:
  graph_layers: 1
  graph_k: 8
data:
  kind: synthetic
  root: ""                     # set by the test (--set data.root=...)
  image_height: 64
  image_width: 80
  n_points: 512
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

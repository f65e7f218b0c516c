# The built-in default: the synthetic dataset of kgpose_synth, sized for 2 CPU cores and a training budget of
# about 30 minutes (scripts/demo.sh). Frames are rendered at 160x120 (a quarter of YCB's 640x480 in each
# dimension, with the intrinsics scaled alike) and 2,048 points are sampled per frame, 1/6 of the paper's 12,800.
# The one-cycle schedule spans epochs * steps_per_epoch; max_minutes stops early with a checkpoint if the
# machine is slower than planned (the schedule then ends unfinished, so size `epochs` to the time budget).
# The dataset it is sized for is scripts/demo.sh's: 896 one-frame scenes (800 train, 32 val, 64 test). 800 different
# scenes beat 200 scenes x 4 views on the same held-out test (73.7 / 41.2 against 67.2 / 36.7 ADD-S / ADD(S)), and
# 4,000 one-frame scenes gave no more in the same 4,000 steps (73.6 / 41.3; docs/benchmarks.md, 2026-12-20).
model:
  # KGposeConfig::small(): a quarter of the paper's widths.
  pretrained_resnet: ""
  rgb_width_mult: 0.25
  randla_d_out: [8, 16, 32, 64]
  ds_rgbd_channels: [16, 32, 64, 128]
  up_rgbd_channels: [64, 32, 16]
  final_rgbd_channels: 32
  attention_reduction: 4          # keeps >= 4 hidden units in the narrowest CBAM gates
  seg_hidden: [32, 32]
  kp_hidden: [32, 32]
  kp_graph_channels: 16
  graph_width: 16
  graph_layers: 2
  graph_k: 8
  graph_out: 32
  rot_hidden: [256, 128]
  trans_hidden: [32, 32]
  # The object-level pose encoder (docs/decisions.md "Object-level pose encoder", "Object crops"), not the
  # paper's keypoint-graph branch: it gives R and t from each segment's own points; at inference it reads every
  # pixel with measured depth of a predicted segment (object_dense) and leaves out its outlying points
  # (object_outlier_factor); the normals are left out of its input (noise at 160x120).
  object_encoder: [64, 128, 256]
  object_translation: true
  object_dense: true
  object_normals: false
  object_outlier_factor: 2        # inference: a predicted segment's points far from its median point left out
data:
  kind: synthetic
  root: data/synthetic
  train_split: train
  val_split: val
  image_height: 120
  image_width: 160
  input_scale: 1.0
  n_points: 2048
  n_model_points: 200
  real_ratio: 0.0
  augment: true
  num_workers: 1
train:
  epochs: 30                   # 6,000 steps on the demo's 800 training frames (0.26 s per step beside the
                               # crop stream): ~27 minutes in all with the validations
  batch_size: 4
  lr: 0.002
  weight_decay: 0.01
  # Loss weights (docs/decisions.md, "Loss weights of the synthetic preset"): the trunk learns the segmentation
  # only (alpha; with the paper's alpha = 2 and gamma = 1 a network trained from scratch in 30 minutes barely
  # learns to segment), the object encoder its R and t from the object crops only (beta = gamma = delta = 0: its
  # poses need no keypoint votes, and the in-network pose loss on the sampled points disturbed it).
  # configs/ycb.yaml keeps the paper's weights.
  alpha: 100
  beta: 0
  gamma: 0
  delta_first: 0
  delta_second: 0
  # The encoder's own lr and its side stream: ground-truth object crops of the training frames, 32 a step, on a
  # thread of their own beside the network's steps (one compute thread each on 2 cores: ~40,000 crop steps of
  # ~36 ms in the 30 minutes; two threads on one stream scale poorly, docs/decisions.md "Object crops"); the
  # encoder anneals with the network's schedule past its peak. Every other crop loses up to 30 % of its points
  # from one side (object_crop_cut), as a predicted segment may: held out 83.2 / 63.2 ADD-S / ADD(S) and a
  # median rotation error of 32 deg against 82.8 / 62.4 and 42 deg with whole crops (docs/benchmarks.md).
  object_encoder_lr: 0.001
  object_crops: 32
  object_crop_points: 128
  object_crop_cut: 0.3
  object_crop_threads: 1
  object_crop_pretrain_steps: 0
  log_every: 10
  checkpoint_every: 200
  keep_last: 2
  max_minutes: 30
  # Before each validation the BatchNorm running statistics are re-estimated over 32 batches (128 frames,
  # ~8 s): RandLA-Net's (momentum 0.99, as FFB6D ports it) are otherwise those of the last batch alone, and
  # two checkpoints 100 steps apart scored 60.9 and 71.5 held-out ADD-S (67.6 and 70.1 recalibrated).
  precise_bn_batches: 32
eval:
  split: val
  every_epochs: 5
  max_frames: 32
  # Each pose refined by ICP on its segment's measured depth pixels (docs/decisions.md, "ICP refinement"; not
  # the paper's): on the validation split 85.4 / 71.9 ADD-S / ADD(S), median R 19.5 deg without it, 89.1 / 76.2
  # and 10.3 deg with it. configs/ycb.yaml keeps the paper's pipeline (0: off).
  icp_iterations: 60
  icp_max_distance: 0.03

# The demo (`segtrack demo --out runs/demo`): procedural data generated on first use, the paper's
# model (Table 3 cfg9: ResNet+PONO in every stage, Bi-ConvLSTM w=0.8, association vectors from
# the mask) shrunk to train from scratch on 2 CPU cores within minutes:
# ResNet-18 at 1/4 width with GroupNorm (no pretrained weights, batches of one window), 128x256
# frames, windows of 4 frames. The FPN layout replaces Track R-CNN's C4 one: at this size conv4
# is a map whose cells are wider than a pedestrian, and C4 runs conv5 on every RoI, so FPN both
# trains faster per step and detects better.
# A fixed number of optimiser steps (`trainer.max_steps`) with the cosine schedule by step: two
# runs give the same network on any machine (for one torch thread count), and the whole demo
# stays within about 15 minutes on 2 CPU cores.
# `segtrack demo` then tunes the tracker's score thresholds on the train sequences (the
# `tracker_overrides` below only serve the validation passes during training).
# The runs that chose these values: docs/experiments.md.
#
#   python train.py fit --config configs/demo.yaml
seed_everything: 0
run_name: demo
trainer:
  accelerator: cpu
  devices: 1
  max_epochs: 100              # max_steps ends the run first
  max_steps: 2400              # the run's length and the cosine schedule's (within the first epoch)
  check_val_every_n_epoch: null   # an epoch (3,264 windows) is longer than the run:
  val_check_interval: 1200         # validate (val/ scalars, TensorBoard panels) at steps 1200 and 2400
  num_sanity_val_steps: 0
  log_every_n_steps: 10
  gradient_clip_val: 5.0
  enable_progress_bar: true   # a tqdm bar on a terminal, else a line every --progress_every_n_steps (100) steps
  enable_model_summary: false
checkpoint:
  monitor: val/sMOTSA_mean
  mode: max
last_every_n_steps: 250   # last.ckpt for resuming (41 MB each: not too often)
model:
  class_path: segtrack.training.SegTrackModule
  init_args:
    network:
      backbone_depth: 18
      base_width: 16
      norm: group
      pono_stages: [1, 2, 3, 4]
      layout: fpn
      fpn_channels: 32
      temporal: bilstm
      temporal_layers: 1
      temporal_hidden: 8     # ConvLSTM channels: the one at P2 (32x64) is the costliest layer; 8 train
                             # faster than 16 and scored higher in the same time
      temporal_weight: 0.8
      stream_overlap: 0      # windows do not overlap: each frame passes the network once (as cfg6-cfg9)
      association_source: mask
      embedding_dim: 128
      anchor_sizes: [8, 16, 32, 64, 128]   # one per FPN level (P2..P6)
      anchor_ratios: [0.4, 1.0, 2.5]       # h/w: cars 0.4-0.5, pedestrians 2.4-2.8 (procedural sprites)
      rpn_batch_size_per_image: 64
      rpn_pre_nms_top_n_train: 300
      rpn_post_nms_top_n_train: 100
      rpn_pre_nms_top_n_test: 150
      rpn_post_nms_top_n_test: 50
      box_batch_size_per_image: 64   # the FPN box head is cheap (C4 ran conv5 per RoI)
      box_positive_fraction: 0.5
      mask_head_channels: 32
      mask_rois_per_image: 8         # of up to 32 positives per frame (<= 6 objects), spread over the
                                     # objects: the mask branch dominated a step
      # The mask head also sees the frame's pixels (MaskDetailHead; +4% step time): at stride 4 a
      # 15-px-wide pedestrian covers four feature cells, the pixels give its edges.
      mask_image_detail: true
      detections_per_img: 20
    loss_weights:
      loss_objectness: 1.0
      loss_rpn_box_reg: 1.0
      loss_classifier: 1.0
      loss_box_reg: 1.0
      loss_mask: 2.0         # mask quality limits MOTSP; 2.0 raised it at no step cost
      loss_association: 1.0
    optimizer: adam
    lr: 3.0e-3   # the best of 2e-3, 3e-3 and 4e-3 in full demo runs
    lr_schedule: cosine
    warmup_steps: 50
    tracker_config: tracker/default.yaml   # relative to this file
    # Score thresholds for the validation passes, picked on the procedural *train* sequences
    # (never on val) with a demo checkpoint: a briefly trained network scores many false
    # positives highly, so the thresholds sit high.
    tracker_overrides:
      classes:
        car: {score_threshold: 0.97, max_embedding_distance: 1.0, keep_alive: 4}
        pedestrian: {score_threshold: 0.97, max_embedding_distance: 1.0, keep_alive: 6}
    num_val_panels: 4
    # a speed option (same arithmetic): oneDNN's CPU convolutions run channels-last (NHWC) weights
    # and frames faster (bench/train_step.py measures it)
    channels_last: true
data:
  class_path: segtrack.training.MotsDataModule
  init_args:
    root: ../runs/demo_data   # relative to this file: <repository>/runs/demo_data
    window: 4
    stride: 1
    batch_size: 1
    num_workers: 1
    augment:
      hflip_prob: 0.5
      scale_range: [1.0, 1.0]
      brightness: 0.1
      gamma: 0.1
    # Scene variety is what the small model lacks most: many short sequences (192 train x 20
    # frames; each train frame is seen about twice in the run) rather than a few long ones.
    # 128x256 is the generator's design size. The last 16 sequences (788 car / 300 pedestrian
    # masks) are val; generating all 208 takes about 25 s.
    generate_procedural:
      sequences: 208
      val_sequences: 16
      frames: 20
      height: 128
      width: 256
      seed: 0

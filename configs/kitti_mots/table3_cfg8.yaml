# Table 3, configuration 8: ResNet-50 + PONO, Bi-ConvLSTM w=0.8, vector from RoI (paper: 73.7 / 37.3, 10.36 FPS).
#
#   python train.py fit --config configs/kitti_mots/table3_cfg8.yaml \
#       --data.init_args.root /your/KITTI_MOTS \
#       --model.init_args.pretrained_backbone /your/mask_rcnn_coco.pth
#
# KITTI MOTS paths are placeholders: point data.init_args.root at a folder with image_02/,
# instances_txt/ and seqmaps/{train,val}.seqmap (the official split). Hyper-parameters are Track
# R-CNN's (Voigtlaender et al., CVPR 2019): Adam at lr 5e-7 for 40 epochs, one window of 8
# consecutive frames per step (every frame a start, flip shared across the window), frozen batch
# norm, C4 layout (RPN on conv4, RoIs through conv5), 64 sampled RoIs per image, RPN NMS 0.7,
# final NMS 0.5, at most 100 detections per image, tracker tuned per class on val.
# That tiny learning rate assumes the network starts from a Mask R-CNN pretrained on COCO
# (Track R-CNN used COCO + Mapillary): without pretrained weights raise lr (e.g. 1e-4).
seed_everything: 0
run_name: table3_cfg8
trainer:
  accelerator: auto
  devices: auto
  strategy: auto
  precision: 32-true
  max_epochs: 40
  log_every_n_steps: 50
  num_sanity_val_steps: 0
checkpoint:
  monitor: val/sMOTSA_mean     # mean of car and pedestrian sMOTSA on the val split
  mode: max
last_every_n_steps: 500        # mid-epoch last.ckpt for --ckpt_path last after a crash
model:
  class_path: segtrack.training.SegTrackModule
  init_args:
    network:
      backbone_depth: 50
      pono_stages: [1, 2, 3, 4]
      temporal: bilstm
      temporal_layers: 1
      temporal_weight: 0.8
      association_source: roi
      layout: c4
      norm: frozen_bn
      box_batch_size_per_image: 64
      rpn_nms_thresh: 0.7
      box_nms_thresh: 0.5
      detections_per_img: 100
      embedding_dim: 128
      triplet_margin: 0.2
    loss_weights:
      loss_objectness: 1.0
      loss_rpn_box_reg: 1.0
      loss_classifier: 1.0
      loss_box_reg: 1.0
      loss_mask: 1.0
      loss_association: 1.0
    optimizer: adam
    lr: 5.0e-7
    lr_schedule: constant
    tracker_config: configs/tracker/default.yaml
    pretrained_backbone: null  # local ImageNet ResNet or COCO Mask R-CNN state dict
    num_val_panels: 4
data:
  class_path: segtrack.training.MotsDataModule
  init_args:
    root: /path/to/KITTI_MOTS
    train_seqmap: seqmaps/train.seqmap
    val_seqmap: seqmaps/val.seqmap
    window: 8
    stride: 1
    batch_size: 1
    num_workers: 4
    augment:
      hflip_prob: 0.5
      scale_range: [1.0, 1.0]
      brightness: 0.0
      gamma: 0.0

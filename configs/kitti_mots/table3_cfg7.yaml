# Table 3, configuration 7: ResNet-50 + PONO, Bi-ConvLSTM w=0.05, vector from RoI (paper: 72.3 / 34.0, 10.36 FPS).
#
#   python train.py fit --config configs/kitti_mots/table3_cfg7.yaml \
#       --data.init_args.root /your/KITTI_MOTS \
#       --model.init_args.pretrained_backbone /your/resnet50.pth
#
# KITTI MOTS paths are placeholders: point data.init_args.root at a folder with image_02/,
# instances_txt/ and seqmaps/{train,val}.seqmap (the official split). The network and data follow
# Track R-CNN (Voigtlaender et al., CVPR 2019): one window of 8 consecutive frames per step (every
# frame a start, flip shared across the window), frozen batch norm, 64 sampled RoIs per image, RPN
# NMS 0.7, final NMS 0.5, at most 100 detections per image, tracker tuned per class on val; the
# paper's family replaces Track R-CNN's C4 heads (conv5 on every RoI) by FPN heads (a 2-fc box
# head on 7x7 RoIs), the one change that makes it several times faster (docs/speed.md).
# The start is an ImageNet ResNet-50: a torchvision state dict in a local file, e.g. saved once
# on a machine that is online with
#   torch.save(torchvision.models.resnet50(weights="IMAGENET1K_V2").state_dict(), "resnet50.pth")
# or torchvision:ResNet50_Weights.IMAGENET1K_V2 when torchvision's local cache holds it (nothing
# is downloaded). Without one (null) the ResNet starts random, which frozen batch norm does not
# normalise: for smoke runs only.
# Track R-CNN's Adam lr 5e-7 fits only a start where the RPN and heads are pretrained too: a COCO
# Mask R-CNN (torchvision maskrcnn_resnet50_fpn state dict) loads whole into this FPN layout:
#   --model.init_args.pretrained_backbone /your/maskrcnn_coco.pth \
#   --model.init_args.lr 5.0e-7 --model.init_args.warmup_steps 0 --model.init_args.lr_schedule constant
seed_everything: 0
run_name: table3_cfg7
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
      temporal_hidden: 32   # ConvLSTM channels on every FPN level (256 channels): 1/8, as 128 of C4's 1024
      temporal_weight: 0.05
      stream_overlap: 0     # windows share no frame: each frame through the network once (docs/speed.md)
      association_source: roi
      layout: fpn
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
    # Adam: its step does not scale with the gradient, so one 8-frame window per step needs no
    # batch-size rule (SGD's 0.02 is for 16 images); 1e-4 fine-tunes an ImageNet ResNet with a
    # random RPN and heads.
    lr: 1.0e-4
    # linear from lr/10, so the random heads' first large gradients do not wreck the pretrained ResNet
    warmup_steps: 1000
    # by optimiser step, to lr * min_lr_ratio at the last step of max_epochs: the same on every machine
    lr_schedule: cosine
    min_lr_ratio: 0.01
    tracker_config: ../tracker/default.yaml   # relative to this file
    # local torchvision ResNet-50 (ImageNet) or COCO Mask R-CNN state dict, or
    # torchvision:<Enum>.<member> from torchvision's local cache; null = random start (smoke runs)
    pretrained_backbone: null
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

# Track R-CNN plus a mask-IoU term: cost = 0.7 * appearance + 0.3 * (1 - IoU with the track's last mask).
classes:
  car: {score_threshold: 0.85, min_mask_area: 10, max_embedding_distance: 1.0, keep_alive: 4}
  pedestrian: {score_threshold: 0.94, min_mask_area: 10, max_embedding_distance: 1.0, keep_alive: 6}
mask_iou_weight: 0.3

# DeepSORT-style: constant-velocity Kalman filter with chi-square gating, combined
# cost lambda * motion + (1 - lambda) * appearance, matching cascade by time since update,
# tentative tracks confirmed after 3 consecutive hits. Per-class thresholds as Track R-CNN's.
classes:
  car: {score_threshold: 0.85, min_mask_area: 10, max_embedding_distance: 1.0, keep_alive: 4}
  pedestrian: {score_threshold: 0.94, min_mask_area: 10, max_embedding_distance: 1.0, keep_alive: 6}
embedding_update: ema
ema_momentum: 0.9
matching: cascade
n_init: 3
kalman: true
motion_weight: 0.2
nsa: false
gating_threshold: 9.4877
mask_iou_weight: 0.0

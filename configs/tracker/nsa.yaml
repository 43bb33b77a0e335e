# Improved DeepSORT: NSA Kalman filter (measurement noise scaled by 1 - score) and
# global matching instead of the cascade.
classes:
  car: {score_threshold: 0.85, min_mask_area: 10, max_embedding_distance: 1.0, keep_alive: 4}
  pedestrian: {score_threshold: 0.94, min_mask_area: 10, max_embedding_distance: 1.0, keep_alive: 6}
embedding_update: ema
ema_momentum: 0.9
matching: global
n_init: 1
kalman: true
motion_weight: 0.2
nsa: true
gating_threshold: 9.4877
mask_iou_weight: 0.0

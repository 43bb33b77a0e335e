# ByteTrack's second association: detections scoring between
# low_score_threshold and score_threshold start no track, but continue a track seen in the previous
# frame that no confident detection continued, if their mask overlaps its last one by at least
# low_score_min_iou (an object fading into an occlusion scores low). Otherwise Track R-CNN's tracker.
classes:
  car: {score_threshold: 0.85, min_mask_area: 10, max_embedding_distance: 1.0, keep_alive: 4, low_score_threshold: 0.5}
  pedestrian: {score_threshold: 0.94, min_mask_area: 10, max_embedding_distance: 1.0, keep_alive: 6, low_score_threshold: 0.5}
low_score_min_iou: 0.3

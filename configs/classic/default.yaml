# Classic fixed-camera tracker (segtrack track --method classic): no network, no checkpoint.
# The method of "Combining Multiple Tracking Modalities for Vehicle Tracking in Traffic Intersections"
# (Veeraraghavan and Papanikolopoulos). Every key is optional; sizes are source pixels unless noted.
background:
  mixtures: 6               # Gaussians per pixel (the paper's six)
  history: 500              # frames behind OpenCV's own rate, used when learning_rate < 0
  var_threshold: 9.0        # squared Mahalanobis distance from every background Gaussian: foreground
  learning_rate: 0.005      # per frame: a stopped vehicle takes ~100 frames to fade into the background
  shadows: true             # darker pixels of the background's colour are shadow, not object
  shadow_threshold: 0.5     # a shadow is at most this much darker
  bootstrap_frames: 30      # the model starts from these first frames' median (0: from frame 0)
  gain_compensation: true   # undo global illumination changes before the model sees the frame
  realign_fraction: 0.15    # more foreground than this share: test for camera shake (phase correlation)
  reset_fraction: 0.5       # more foreground than this share of the frame: restart from this frame
  max_width: 384            # wider frames are modelled at this width (speed; 768-wide video: exactly half)
blobs:
  open_size: 3              # opening kernel, modelled pixels (removes speckle)
  close_size: 5             # closing kernel, modelled pixels (fills holes)
  min_area: 80              # smaller regions are noise (segtrack tune --method classic on train: 80; 40 before the split)
split:                      # a region whose pixels move two ways is cut in two (touching objects)
  enabled: true             # dense optical flow (OpenCV DIS) at the modelled size, when a region is large enough
  min_region_area: 200      # smaller regions are never tried (source pixels)
  min_speed_difference: 1.0 # pixels / frame (source size) between the two groups' mean motions
  min_separation: 4.5       # that difference over the groups' pooled std (one object's own spread: ~2.7-3.8; the tune's 3.5 splits the test's single object)
  min_share: 0.2            # each group holds at least this share of the region
  min_area: 40              # a group's largest piece must have this many source pixels to be a part
  max_parts: 3              # at most this many parts per region
  keep_pedestrians: false   # true: a region classified a pedestrian is not tried (val: car 28.03 -> 25.31, ped 38.39 -> 39.21)
  flow_scale: 1             # finest pyramid level of the flow: 0 full size (slow), 1 half, 2 quarter
colour_split:               # a region of two side-by-side paints is cut in two (queued or parked vehicles that move alike)
  enabled: false            # off: on held-out procedural clips car sMOTSA +0.8 / +1.1, pedestrian -1.3 / -1.4, 0.79x the speed (docs/classic.md)
  min_region_area: 200      # smaller regions are never tried (source pixels)
  min_chroma: 12.0          # CIELAB chroma a pixel needs to vote (glass, tyres, shadows and grey or white paint do not)
  min_colour_distance: 60.0 # CIELAB (a, b) distance between the two groups' mean colours (tuned on 48 train clips)
  min_separation: 4.5       # that distance over the groups' pooled std (one car's body, windows and shading: 2.6-3.6)
  min_share: 0.2            # each group holds at least this share of the region's coloured pixels
  max_column_overlap_car: 1.0         # a car region may be cut along any line (a car behind a car)
  max_column_overlap_pedestrian: 0.3  # a pedestrian region only side by side (shirt and trousers are stacked)
  min_area: 40              # a group's largest piece must have this many source pixels to be a part
  max_parts: 3              # at most this many parts per region
classify:                   # pedestrian = small + elongated + upright; everything else is a car
  pedestrian_max_area: 0.03       # share of the frame
  pedestrian_min_elongation: 1.6  # long / short side of the oriented box
  pedestrian_max_tilt: 30.0       # degrees between the long side and the vertical
tracker:
  association: jpda         # jpda | hungarian (one-to-one on box IoU)
  mean_shift: true          # colour mean-shift cue fused in the EKF (carries targets through merges)
  n_init: 3                 # matched frames in a row before a target is output (chosen on 48 train clips with backfill)
  backfill: true            # once confirmed, a target's tentative frames are output too: written output lags n_init - 1 frames
  keep_alive: 5             # frames a confirmed target may be missed and keep its id
  min_iou: 0.1              # box IoU a prediction and a region need to match
  gate: 9.21                # squared Mahalanobis gate on the centre (chi-square 99 %, 2 dof)
  merge_overlap: 0.3        # share of a missed target's predicted box inside a region: it merged into it
  absorb_overlap: 0.7       # share of a stray region inside a target's predicted box: a fragment of it
  acceleration_std: 1.0     # process noise, pixels / frame^2
  blob_std: 1.5             # region-centre noise, pixels ...
  area_change_std: 20.0     # ... plus this many pixels per unit of relative area change
  mean_shift_std: 3.0       # floor of the mean-shift centre noise, pixels
  histogram_bins: 8         # colour model bins per RGB channel
  histogram_update: 0.1     # weight of each new look in the colour model
  size_update: 0.5          # weight of each new region size in the target's box
  detection_probability: 0.9  # JPDA P_D
  clutter_density: 0.0001     # JPDA false regions per pixel

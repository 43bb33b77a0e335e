# Road geometry for KITTI's rig: distance of tracked masks, 3D tracks and driver warnings.
# Every key is optional; docs/geometry.md has the runs that chose the priors (train split).
camera_height: 1.65          # metres above the road (KITTI's rig)
estimator: fused             # ground | height | fused (both cues, weighted least squares)
smooth: true                 # smooth the depth along each track (Kalman, constant velocity)
classes:
  car:
    height: 1.5              # metres, the class height prior
    width: 1.6               # metres, box size priors for 3D boxes
    length: 3.9
    contact_offset: 1.5      # metres from the box centre to the lowest visible point (rear wheels)
    top_offset: 2.0          # metres from the box centre to the point seen as the mask's top edge
    height_sigma: 0.1        # metres, spread of the height prior
    ground_sigma: 0.3        # metres, spread of the road height under the object (slopes, kerbs)
  pedestrian:
    height: 1.75
    width: 0.65
    length: 0.85
    contact_offset: 0.0      # feet under the body centre
    top_offset: 0.0
    height_sigma: 0.08
    ground_sigma: 0.3        # pedestrians often stand on a kerb above the road plane
smoothing:
  relative_sigma: 0.04       # depth measurement noise as a fraction of the depth
  acceleration_sigma: 2.0    # m/s^2, relative acceleration of object and ego car
  unreliable_scale: 4.0      # noise factor for a measurement whose cue is hidden
  fps: 10.0                  # KITTI frame rate

# Road geometry for KITTI's rig: distance of tracked masks, 3D tracks and driver warnings.
# Every key is optional; docs/geometry.md has the runs that chose the values (train split).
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
tracking:                    # 3D tracker (Hungarian on 3D distance, births and deaths as AB3DMOT)
  filter: kalman             # kalman | particle
  acceleration_sigma: 3.0    # m/s^2, white-noise acceleration of the constant-velocity model
  gate_distance: 2.0         # metres: a detection farther than this from a track's prediction ...
  gate_per_metre: 0.1        # ... plus this per metre of range, starts a new track instead
  min_hits: 3                # matches before a track is reported (AB3DMOT)
  max_age: 2                 # frames a track may go unmatched before it dies (AB3DMOT on KITTI)
  num_particles: 300         # particle filter only
  seed: 0                    # particle filter draws
  fps: 10.0
  noise_base: 0.2            # metres: measurement spread of a 3D position ...
  noise_along_ray: 0.05      # ... plus this fraction of the range along the viewing ray
  noise_across_ray: 0.01     # ... and this fraction across it
warnings:                    # driver warnings ("Vehicle Detection, Tracking and Behavior Analysis with Enhancing Depth Information", ch. 5)
  lane_half_width: 1.75      # metres: the ego lane is |x| < this (3.5 m lanes)
  roi_depth: 20.0            # metres: warning region of interest = ego lane up to this depth
  lead_depth: 40.0           # metres: a car in the ego lane this close is watched for deceleration
  decel_frames: 3            # distance decreasing over this many consecutive frames ...
  decel_min_drop: 0.3        # ... by at least this many metres in all: deceleration warning
  prediction_horizon: 0.5    # seconds: predicted position inside the ego lane: lane-change warning
  ttc_threshold: 2.5         # seconds: time to collision below this in the ego lane: TTC warning
  min_closing_speed: 0.5     # m/s: slower closing gives no TTC
  merge_gap: 2               # frames: warnings of one track and kind this close form one event
  acceleration_sigma: 1.0    # m/s^2: smoothness of the per-track velocity the rules read

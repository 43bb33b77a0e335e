"""Road geometry of tracked masks: camera and road plane, distance, 3D tracks, driver warnings.

One stage per module, NumPy/SciPy/OpenCV only (no torch):

- ``calib``, ``poses``, ``labels``: the KITTI tracking files (intrinsics, ego poses, 3D labels);
- ``camera``, ``ground``: pinhole projection and the road plane;
- ``measure``, ``distance``, ``smoothing``: mask measurements, monocular depth, depth along a track;
- ``stereo``: SGBM disparity and a mask's stereo depth;
- ``motion3d``, ``track3d``: Kalman and particle filters, the 3D tracker, per-2D-track lifting;
- ``behaviour``: driver warnings and ``warnings.json``;
- ``stage``, ``draw``: the per-frame stage of a tracking run and its overlay drawing;
- ``config``: the YAML configuration (``configs/geometry/default.yaml``);
- ``sequence``, ``evaluate``, ``mot3d``, ``oracle3d``, ``behaviour_eval``: the scores against
  the KITTI 3D labels.
"""

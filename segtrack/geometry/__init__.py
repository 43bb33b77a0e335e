"""Road geometry of tracked masks: camera and road plane, distance, 3D tracks, driver warnings.

One stage per module, NumPy/SciPy/OpenCV only (no torch):

- ``calib``, ``poses``, ``labels``: the KITTI tracking files (intrinsics, ego poses, 3D labels);
- ``camera``, ``ground``: pinhole projection and the road plane;
- ``measure``, ``distance``, ``smoothing``: mask measurements, monocular depth, depth along a track;
- ``config``: the YAML configuration (``configs/geometry/default.yaml``);
- ``evaluate``: the scores against the KITTI 3D labels.
"""

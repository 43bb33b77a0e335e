"""Monocular distance of an object mask: ground contact, box height with a class prior, and fusion.

One geometric model links the two cues. An object stands on the road ``Y`` metres below the
camera (the camera height), is ``H`` metres tall, and its depth ``Z`` is that of the bottom
centre of its 3D box (what KITTI labels). Its lowest mask pixel ``v_b`` is where the road meets
its nearest part, ``a`` metres in front of the centre (``contact_offset``: about half a car's
length minus the overhang, zero for a pedestrian); its top edge ``v_t`` lies ``b`` metres in
front (``top_offset``). With ``beta = (v_b - cy) / fy`` and ``tau = (v_t - cy) / fy``:

    Y = beta * (Z - a)                              (ground contact on the road plane)
    H = beta * (Z - a) - tau * (Z - b)              (the object's height)

- ``ground``: the first equation with the configured camera height ``Y``;
- ``height``: the second with the class height prior ``H``;
- ``fused``: the depth that best explains both priors, weighted least squares with the
  configured spreads (``ground_sigma`` for the road height under the object, which changes with
  slopes, kerbs and the car's pitch; ``height_sigma`` for the class's height). Both residuals are
  linear in ``Z``, so the solution is closed-form.

The road plane here is level (pitch 0); :class:`segtrack.geometry.ground.GroundPlane` handles a
pitched camera for back-projecting single pixels. A measurement whose bottom is hidden (another
object in front of it, or the image edge) or whose top is cut is flagged: the fusion then drops
the cue it breaks and the estimate is marked ``reliable = False``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from segtrack.geometry.calib import CameraIntrinsics
from segtrack.geometry.measure import MaskMeasurement

ESTIMATORS = ("ground", "height", "fused")


@dataclass(frozen=True)
class ClassPrior:
    """Size and contact priors of one class (metres)."""

    height: float
    width: float
    length: float
    contact_offset: float
    top_offset: float
    height_sigma: float
    ground_sigma: float


@dataclass(frozen=True)
class DistanceEstimate:
    """Depth ``z`` (metres, along the optical axis) and lateral offset ``x`` (metres, right of
    the optical axis) of an object's bottom centre; ``reliable`` is False where the cue the
    estimate rests on is hidden or cut; ``z`` is NaN where no estimate exists."""

    z: float
    x: float
    reliable: bool


def _beta_tau(m: MaskMeasurement, camera: CameraIntrinsics) -> tuple[float, float]:
    return (m.v_bottom - camera.cy) / camera.fy, (m.v_top - camera.cy) / camera.fy


def _lateral(z: float, m: MaskMeasurement, camera: CameraIntrinsics) -> float:
    return (m.u_center - camera.cx) * z / camera.fx if math.isfinite(z) else math.nan


def ground_distance(m: MaskMeasurement, camera: CameraIntrinsics, prior: ClassPrior, camera_height: float) -> DistanceEstimate:
    """Depth from the mask's lowest pixel back-projected onto the road plane; NaN above the horizon."""
    beta, _ = _beta_tau(m, camera)
    z = prior.contact_offset + camera_height / beta if beta > 0 else math.nan
    reliable = math.isfinite(z) and not (m.bottom_occluded or m.touches_bottom)
    return DistanceEstimate(z, _lateral(z, m, camera), reliable)


def height_distance(m: MaskMeasurement, camera: CameraIntrinsics, prior: ClassPrior) -> DistanceEstimate:
    """Depth from the mask's height in pixels and the class height prior."""
    beta, tau = _beta_tau(m, camera)
    slope = beta - tau  # = height_px / fy > 0
    z = (prior.height + beta * prior.contact_offset - tau * prior.top_offset) / slope
    if not z > 0:
        z = math.nan
    reliable = math.isfinite(z) and not (m.bottom_occluded or m.top_occluded or m.touches_bottom or m.touches_top)
    return DistanceEstimate(z, _lateral(z, m, camera), reliable)


def fused_distance(m: MaskMeasurement, camera: CameraIntrinsics, prior: ClassPrior, camera_height: float) -> DistanceEstimate:
    """Weighted least-squares depth from both cues (module docstring); a cue whose pixels are
    hidden is left out, and with both hidden both are kept and the estimate is unreliable."""
    beta, tau = _beta_tau(m, camera)
    use_ground = not (m.bottom_occluded or m.touches_bottom) and beta > 0
    use_height = not (m.top_occluded or m.touches_top or m.bottom_occluded or m.touches_bottom)
    reliable = use_ground or use_height
    if not reliable:
        use_ground = beta > 0
        use_height = True
    num = den = 0.0
    if use_ground:
        # residual (beta * (Z - a) - Y) / sigma_Y
        g = beta / prior.ground_sigma
        num += g * (beta * prior.contact_offset + camera_height) / prior.ground_sigma
        den += g * g
    if use_height:
        h = (beta - tau) / prior.height_sigma
        num += h * (beta * prior.contact_offset - tau * prior.top_offset + prior.height) / prior.height_sigma
        den += h * h
    z = num / den if den > 0 else math.nan
    if not z > 0:
        z = math.nan
    return DistanceEstimate(z, _lateral(z, m, camera), reliable and math.isfinite(z))


def estimate_distance(
    name: str, m: MaskMeasurement, camera: CameraIntrinsics, prior: ClassPrior, camera_height: float
) -> DistanceEstimate:
    """The estimator called ``name`` (one of :data:`ESTIMATORS`)."""
    if name == "ground":
        return ground_distance(m, camera, prior, camera_height)
    if name == "height":
        return height_distance(m, camera, prior)
    if name == "fused":
        return fused_distance(m, camera, prior, camera_height)
    raise ValueError(f"estimator: expected one of {', '.join(ESTIMATORS)}, got {name!r}")

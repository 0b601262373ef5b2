"""The ideal pinhole camera: projection of world points and back-projection of pixels.

Used by the simulated cameras for exact ground truth and by perception to turn a detection into a
bearing and a position.  Image convention: pixel (u, v) = (0, 0) is the centre of the top-left
pixel, u to the right, v down.
"""

from __future__ import annotations

import math

import numpy as np

from aircatch.messages import CameraIntrinsics


def intrinsics_from_fovy(width: int, height: int, fovy_deg: float) -> CameraIntrinsics:
    """Square-pixel intrinsics of a camera with vertical field of view ``fovy_deg``."""
    fy = 0.5 * height / np.tan(np.radians(fovy_deg) / 2)
    return CameraIntrinsics(width, height, fy, fy, (width - 1) / 2, (height - 1) / 2)


def fovy_from_fy(height: int, fy: float) -> float:
    """Vertical field of view (deg) of focal length ``fy`` (px)."""
    return float(np.degrees(2 * np.arctan(0.5 * height / fy)))


def project(K: CameraIntrinsics, R_WC: np.ndarray, p_WC: np.ndarray, p_W: np.ndarray) -> np.ndarray:
    """Pixel coordinates of world points.

    Parameters
    ----------
    K : intrinsics
    R_WC : (3, 3) camera axes in the world frame.
    p_WC : (3,) camera centre in the world (m).
    p_W : (3,) or (N, 3) world points (m).

    Returns
    -------
    (3,) or (N, 3) ndarray of (u, v, depth): pixels and the depth along the optical axis (m).
    Points behind the camera get a negative depth and their (u, v) must not be used.
    """
    pts = np.atleast_2d(p_W)
    p_C = (pts - p_WC) @ R_WC
    z = p_C[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K.fx * p_C[:, 0] / z + K.cx
        v = K.fy * p_C[:, 1] / z + K.cy
    out = np.stack([u, v, z], axis=1)
    return out[0] if np.ndim(p_W) == 1 else out


def pixel_ray(K: CameraIntrinsics, u: float, v: float) -> np.ndarray:
    """Unit ray (3,) in the camera frame through pixel (u, v)."""
    r = np.array([(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0])
    return r / np.linalg.norm(r)


def sphere_image_diameter(K: CameraIntrinsics, diameter: float, distance: float) -> float:
    """Apparent diameter (px) of a sphere of ``diameter`` (m) whose centre is ``distance`` (m) from
    the camera, measured near the image centre: d = 2 f tan(asin(R / r))."""
    half = np.arcsin(np.clip(0.5 * diameter / distance, 0.0, 1.0))
    return float(2 * K.fy * np.tan(half))


def sphere_image_circle(K: CameraIntrinsics, R_WC: np.ndarray, p_WC: np.ndarray, p_W: np.ndarray,
                        diameter: float) -> np.ndarray:
    """The circle a detector fits to the image of a sphere: (u, v, d) in px.

    Off the optical axis a sphere images as an ellipse, elongated along the radial direction,
    whose centre is not the projection of the sphere's centre.  With theta the angle of the
    centre from the optical axis and alpha = asin(R / r) the sphere's angular radius, on the
    unit-focal image plane the ellipse spans tan(theta - alpha) .. tan(theta + alpha) radially
    and has the tangential semi-axis sin(alpha) / sqrt(cos^2 theta - sin^2 alpha).  A least-squares
    circle lands on its centre with a radius close to the mean of its semi-axes; ``d`` is twice
    that mean (on the axis, d = 2 f tan(alpha) as in :func:`sphere_image_diameter`).

    Parameters
    ----------
    K : intrinsics (square pixels assumed; ``fy`` scales the diameter).
    R_WC, p_WC : camera pose, as in :func:`project`.
    p_W : (3,) sphere centre in the world (m).
    diameter : sphere diameter (m).

    Raises
    ------
    ValueError
        When the sphere is not wholly in front of the camera (its image is no ellipse).
    """
    p_C = (np.asarray(p_W, float) - p_WC) @ R_WC
    dist = float(np.linalg.norm(p_C))
    theta = float(np.arctan2(np.hypot(p_C[0], p_C[1]), p_C[2]))
    alpha = float(np.arcsin(min(0.5 * diameter / dist, 1.0)))
    if theta + alpha >= np.pi / 2 - 1e-9:
        # Floats, not the array: the camera model meets this for every ball behind a camera, and
        # numpy's array printing costs more than the whole projection.
        raise ValueError(f"sphere at p_C=({p_C[0]:.3f}, {p_C[1]:.3f}, {p_C[2]:.3f}) m (diameter "
                         f"{diameter} m) is not wholly in front of the camera")
    rho, mean_semi_axis = sphere_ellipse(theta, alpha)
    phi = np.arctan2(p_C[1], p_C[0])
    return np.array([K.cx + K.fx * rho * np.cos(phi), K.cy + K.fy * rho * np.sin(phi),
                     2.0 * K.fy * mean_semi_axis])


def sphere_ellipse(theta: float, alpha: float) -> tuple[float, float]:
    """Distance of the ellipse centre from the principal point and mean semi-axis, both on the
    unit-focal image plane, of a sphere seen at angle ``theta`` with angular radius ``alpha``.

    Plain floats and :mod:`math` (the same libm results as numpy's, at a fraction of the cost):
    the range inversion calls this tens of thousands of times per mission.
    """
    lo, hi = math.tan(theta - alpha), math.tan(theta + alpha)
    sin_a = math.sin(alpha)
    # ``** 2`` rather than ``x * x``: libm's pow, as numpy's scalar power, so the bits do not move.
    den2 = math.cos(theta) ** 2 - sin_a ** 2
    # Outside the domain (the sphere's cone reaching 90 degrees off axis) this is NaN (inf at
    # its edge), which the callers check for; math would raise where numpy gave those.
    if den2 > 0.0:
        minor = sin_a / math.sqrt(den2)
    elif den2 == 0.0 and sin_a != 0.0:
        minor = math.copysign(math.inf, sin_a)
    else:
        minor = math.nan
    return 0.5 * (hi + lo), 0.5 * (0.5 * (hi - lo) + minor)

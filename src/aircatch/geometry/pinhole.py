"""The ideal pinhole camera: projection of world points and back-projection of pixels.

Used by the simulated cameras for exact ground truth and by perception to turn a detection into a
bearing and a position.  Image convention: pixel (u, v) = (0, 0) is the centre of the top-left
pixel, u to the right, v down.
"""

from __future__ import annotations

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

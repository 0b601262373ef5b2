"""Range and position of the ball from its known size (monocular; the r of eq. 3).

On the optical axis a sphere of diameter D at distance r images as a disc of diameter
d = 2 f tan(asin(D / (2 r))), hence r = D / (2 sin(atan(d / (2 f)))), which tends to r = f D / d
for small apparent sizes.  Off the axis the image is an ellipse; :func:`ball_in_camera` inverts
the model of :func:`aircatch.geometry.pinhole.sphere_image_circle` so that a ball at the edge of
the view is not placed several per cent too far.
"""

from __future__ import annotations

import numpy as np

from aircatch.errors import InvalidStateError
from aircatch.geometry.pinhole import sphere_ellipse
from aircatch.messages import BallDetection, BallEstimate, BallTrack, CameraIntrinsics


def range_from_diameter(d_px: float, f_px: float, diameter_m: float, exact: bool = True) -> float:
    """Distance (m) from the camera centre to a sphere's centre on the optical axis.

    Parameters
    ----------
    d_px : apparent diameter (px).
    f_px : focal length (px).
    diameter_m : true diameter D (m).
    exact : r = D / (2 sin(atan(d / 2f))) if True, else the small-angle r = f D / d.
    """
    if not d_px > 0:
        raise InvalidStateError(f"apparent diameter must be positive, got {d_px} px")
    if not exact:
        return f_px * diameter_m / d_px
    return diameter_m / (2.0 * np.sin(np.arctan(d_px / (2.0 * f_px))))


def range_sigma(d_px: float, sigma_d_px: float, f_px: float, diameter_m: float) -> float:
    """1-sigma of :func:`range_from_diameter` (exact) from the diameter's 1-sigma (m).

    With beta = atan(d / 2f): |dr/dd| = D cos^3(beta) / (4 f sin^2(beta)), about r^2 / (f D): the
    uncertainty grows with the square of the range.
    """
    beta = np.arctan(d_px / (2.0 * f_px))
    return float(diameter_m * np.cos(beta) ** 3 / (4.0 * f_px * np.sin(beta) ** 2) * sigma_d_px)


def ball_in_camera(K: CameraIntrinsics, u: float, v: float, d_px: float, diameter_m: float) -> np.ndarray:
    """Ball centre p_C (3,) in the camera frame (m) from its image circle (u, v, d) in px.

    Solves sphere_image_circle(...) = (u, v, d) for the direction and the angular radius of the
    sphere by Newton's method, started from the on-axis answer.
    """
    if not d_px > 0:
        raise InvalidStateError(f"apparent diameter must be positive, got {d_px} px")
    xn, yn = (u - K.cx) / K.fx, (v - K.cy) / K.fy
    target = np.array([np.hypot(xn, yn), d_px / (2.0 * K.fy)])
    z0 = np.array([np.arctan(target[0]), np.arctan(target[1])])  # (theta, alpha), on-axis answer
    z = z0.copy()
    for _ in range(20):
        g = np.array(sphere_ellipse(*z)) - target
        if np.max(np.abs(g)) < 1e-12:
            break
        h = 1e-7
        J = np.column_stack([(np.array(sphere_ellipse(z[0] + h, z[1])) - target - g) / h,
                             (np.array(sphere_ellipse(z[0], z[1] + h)) - target - g) / h])
        z = z - np.linalg.solve(J, g)
        # Keep the iterate where the model is defined: sphere wholly in front of the camera.
        z[1] = np.clip(z[1], 1e-9, np.pi / 2 - 1e-6)
        z[0] = np.clip(z[0], 0.0, np.pi / 2 - z[1] - 1e-6)
    # Near the edge of the model's domain (a big ball far off-axis) Newton can step out of
    # it; the on-axis answer is then the best there is.
    theta, alpha = z if np.all(np.isfinite(z)) else z0
    r = 0.5 * diameter_m / np.sin(alpha)
    phi = np.arctan2(yn, xn)
    return r * np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])


def estimate_ball(K: CameraIntrinsics, t: float, uvd: np.ndarray, cov_uvd: np.ndarray,
                  diameter_m: float, uvd_rate: np.ndarray | None = None,
                  R_WC: np.ndarray | None = None, p_WC: np.ndarray | None = None) -> BallEstimate:
    """Range, camera-frame and (given the camera pose) world-frame position of the ball.

    Parameters
    ----------
    K : intrinsics.
    t : time of validity (s).
    uvd : (3,) image circle (u, v, d) in px.
    cov_uvd : (3, 3) its covariance (px^2).
    diameter_m : the ball's true diameter (m).
    uvd_rate : optional (3,) rates (du, dv, dd) in px/s, for the range rate.
    R_WC, p_WC : optional camera pose (camera axes in the world, camera centre in m).

    Returns
    -------
    BallEstimate; uncertainties are propagated to first order (numerical Jacobian).
    """
    uvd = np.asarray(uvd, float)
    p_C = ball_in_camera(K, *uvd, diameter_m)
    J = np.empty((3, 3))
    for k in range(3):
        h = np.zeros(3)
        h[k] = 1e-3 * max(1.0, uvd[2])
        J[:, k] = (ball_in_camera(K, *(uvd + h), diameter_m) - ball_in_camera(K, *(uvd - h), diameter_m)) / (2 * h[k])
    cov_C = J @ cov_uvd @ J.T
    r = float(np.linalg.norm(p_C))
    grad_r = p_C @ J / r  # dr/d(u, v, d) = (p_C / r)' dp_C/d(u, v, d)
    rate = 0.0 if uvd_rate is None else float(grad_r @ np.asarray(uvd_rate, float))
    sigma = float(np.sqrt(max(grad_r @ cov_uvd @ grad_r, 0.0)))
    p_W = cov_W = None
    if R_WC is not None and p_WC is not None:
        # p_W = R_WC p_C + p_WC ;  cov_W = R_WC cov_C R_WC'
        p_W = R_WC @ p_C + p_WC
        cov_W = R_WC @ cov_C @ R_WC.T
    return BallEstimate(t=t, range_m=r, range_sigma_m=sigma, range_rate_mps=rate, p_C=p_C,
                        cov_C=cov_C, p_W=p_W, cov_W=cov_W)


def estimate_from_track(K: CameraIntrinsics, track: BallTrack, diameter_m: float,
                        R_WC: np.ndarray | None = None, p_WC: np.ndarray | None = None) -> BallEstimate:
    """:func:`estimate_ball` of a track, with the range rate from its (du, dv, dd)."""
    return estimate_ball(K, track.t, np.array([track.u, track.v, track.d]), track.covariance[:3, :3],
                         diameter_m, np.array([track.du, track.dv, track.dd]), R_WC, p_WC)


def estimate_from_detection(K: CameraIntrinsics, det: BallDetection, diameter_m: float,
                            R_WC: np.ndarray | None = None, p_WC: np.ndarray | None = None) -> BallEstimate:
    """:func:`estimate_ball` of a single detection (range rate 0)."""
    cov = np.zeros((3, 3))
    cov[:2, :2] = det.cov_uv
    cov[2, 2] = det.diameter_sigma_px ** 2
    return estimate_ball(K, det.t, np.array([det.u, det.v, det.diameter_px]), cov, diameter_m,
                         None, R_WC, p_WC)

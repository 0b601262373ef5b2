"""Range and position of the ball from its known size (monocular; the r of eq. 3).

On the optical axis a sphere of diameter D at distance r images as a disc of diameter
d = 2 f tan(asin(D / (2 r))), hence r = D / (2 sin(atan(d / (2 f)))), which tends to r = f D / d
for small apparent sizes.  Off the axis the image is an ellipse; :func:`ball_in_camera` inverts
the model of :func:`aircatch.geometry.pinhole.sphere_image_circle` so that a ball at the edge of
the view is not placed several per cent too far.
"""

from __future__ import annotations

import math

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
    return np.array(_ball_in_camera(K, u, v, d_px, diameter_m))


def _ball_in_camera(K: CameraIntrinsics, u: float, v: float, d_px: float,
                    diameter_m: float) -> tuple[float, float, float]:
    """:func:`ball_in_camera` as a tuple, on plain floats: a mission calls it some 60,000 times
    (with the Jacobian of :func:`estimate_ball`), where small numpy arrays cost far more than
    the arithmetic.  Every operation is the one the numpy form did, in the same order, so the
    results are the same to the bit."""
    if not d_px > 0:
        raise InvalidStateError(f"apparent diameter must be positive, got {d_px} px")
    xn, yn = (u - K.cx) / K.fx, (v - K.cy) / K.fy
    # numpy's hypot is libm's; math.hypot rounds differently in the last bit.
    rho_t, half_t = float(np.hypot(xn, yn)), d_px / (2.0 * K.fy)
    theta0, alpha0 = math.atan(rho_t), math.atan(half_t)  # the on-axis answer
    theta, alpha = theta0, alpha0
    h = 1e-7
    for _ in range(20):
        g0, g1 = sphere_ellipse(theta, alpha)
        g0, g1 = g0 - rho_t, g1 - half_t
        if abs(g0) < 1e-12 and abs(g1) < 1e-12:
            break
        # Forward differences: column k of the Jacobian is (f(z + h e_k) - target - g) / h.
        a0, a1 = sphere_ellipse(theta + h, alpha)
        b0, b1 = sphere_ellipse(theta, alpha + h)
        d0, d1 = _solve_2x2((a0 - rho_t - g0) / h, (b0 - rho_t - g0) / h,
                            (a1 - half_t - g1) / h, (b1 - half_t - g1) / h, g0, g1)
        theta, alpha = theta - d0, alpha - d1
        # Keep the iterate where the model is defined: sphere wholly in front of the camera.
        alpha = _clip(alpha, 1e-9, math.pi / 2 - 1e-6)
        theta = _clip(theta, 0.0, math.pi / 2 - alpha - 1e-6)
    # Near the edge of the model's domain (a big ball far off-axis) Newton can step out of
    # it; the on-axis answer is then the best there is.
    if not (math.isfinite(theta) and math.isfinite(alpha)):
        theta, alpha = theta0, alpha0
    r = 0.5 * diameter_m / math.sin(alpha)
    phi = math.atan2(yn, xn)
    s = math.sin(theta)
    return r * (s * math.cos(phi)), r * (s * math.sin(phi)), r * math.cos(theta)


def rotated_image_circle(K: CameraIntrinsics, u: float, v: float, d_px: float,
                         R_NC: np.ndarray) -> tuple[float, float, float]:
    """The image circle (u, v, d) in px that a camera turned by ``R_NC`` about its own centre
    (new axes from the old: x_N = R_NC x_C) sees of the sphere imaged as (u, v, d).

    A sphere's image grows off the axis (:func:`aircatch.geometry.pinhole.sphere_ellipse`): by
    1 / cos(theta) across, more along the radius.  Moving only the centre keeps the old size at
    the new angle, and the range from that size is off by the ratio of the two growths: 8 % for a
    camera pitched 20 degrees with the ball at the image centre, over 20 % with the ball near the
    bottom edge.  So the sphere's direction and angular radius are solved for in the old camera
    (:func:`ball_in_camera` on a unit sphere: neither depends on its size) and imaged again in
    the new one.
    """
    x, y, z = _ball_in_camera(K, u, v, d_px, 1.0)
    n = R_NC @ np.array([x, y, z])
    r = float(np.linalg.norm(n))
    if not n[2] > 0.0:
        raise InvalidStateError(f"the sphere imaged at ({u:.1f}, {v:.1f}) px lies behind the turned camera")
    rho, half = sphere_ellipse(math.acos(min(n[2] / r, 1.0)), math.asin(0.5 / r))
    if not (math.isfinite(rho) and math.isfinite(half) and half > 0.0):
        # The sphere's cone reaches 90 deg off the turned camera's axis: no ellipse images it.
        raise InvalidStateError(f"the sphere imaged at ({u:.1f}, {v:.1f}) px has no image in the turned camera")
    phi = math.atan2(n[1], n[0])
    return K.cx + K.fx * rho * math.cos(phi), K.cy + K.fy * rho * math.sin(phi), 2.0 * K.fy * half


def _solve_2x2(a00: float, a01: float, a10: float, a11: float, b0: float, b1: float) -> tuple[float, float]:
    """x of [[a00, a01], [a10, a11]] x = (b0, b1), with LAPACK's arithmetic as numpy's solve
    runs it (OpenBLAS getrf/getrs: partial pivoting, the column scaled by the pivot's
    reciprocal), so that the Newton iterates are the bits they were.

    Raises
    ------
    numpy.linalg.LinAlgError
        For a singular matrix, as numpy.linalg.solve.
    """
    if abs(a10) > abs(a00):
        a00, a01, a10, a11, b0, b1 = a10, a11, a00, a01, b1, b0
    if a00 == 0.0:
        raise np.linalg.LinAlgError("Singular matrix")
    m = a10 * (1.0 / a00)
    u11 = a11 - m * a01
    if u11 == 0.0:
        raise np.linalg.LinAlgError("Singular matrix")
    x1 = (b1 - m * b0) / u11
    return (b0 - x1 * a01) / a00, x1


def _clip(x: float, lo: float, hi: float) -> float:
    """numpy's clip of a float: NaN stays NaN, and hi wins where lo > hi."""
    return x if x != x else min(max(x, lo), hi)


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
    c = [float(x) for x in np.asarray(uvd, float)]
    p_C = np.array(_ball_in_camera(K, *c, diameter_m))
    J = np.empty((3, 3))
    step = 1e-3 * max(1.0, c[2])
    for k in range(3):
        # Central differences; x + 0.0 and x - 0.0 on the other components, as the vector form.
        h = [step if i == k else 0.0 for i in range(3)]
        plus = _ball_in_camera(K, *(x + e for x, e in zip(c, h)), diameter_m)
        minus = _ball_in_camera(K, *(x - e for x, e in zip(c, h)), diameter_m)
        J[:, k] = [(a - b) / (2 * step) for a, b in zip(plus, minus)]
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

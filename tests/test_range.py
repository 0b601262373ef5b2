"""Range from the known ball size, and the ball's camera and world positions."""

from __future__ import annotations

import numpy as np
import pytest

from aircatch.errors import InvalidStateError
from aircatch.geometry.pinhole import (intrinsics_from_fovy, pixel_ray, project, sphere_image_circle,
                                       sphere_image_diameter)
from aircatch.geometry.rotations import euler_to_matrix
from aircatch.messages import BallTrack, TrackState
from aircatch.perception.range import (ball_in_camera, estimate_ball, estimate_from_track,
                                       range_from_diameter, range_sigma, rotated_image_circle)

K = intrinsics_from_fovy(640, 480, 43.3)
D = 0.18  # m, the ball


@pytest.mark.parametrize("r", [0.5, 1.0, 2.0, 5.0, 10.0, 30.0, 60.0])
def test_range_inverts_the_apparent_size(r):
    d = sphere_image_diameter(K, D, r)
    assert range_from_diameter(d, K.fy, D) == pytest.approx(r, rel=1e-9)
    if r >= 1.0:  # the small-angle r = f D / d is within 1 % from one metre on
        assert range_from_diameter(d, K.fy, D, exact=False) == pytest.approx(r, rel=0.01)
    assert range_from_diameter(K.fy * D / r, K.fy, D, exact=False) == pytest.approx(r, rel=1e-12)


def test_range_uncertainty_grows_with_the_square_of_the_range():
    sigma_d = 0.5
    s = [range_sigma(sphere_image_diameter(K, D, r), sigma_d, K.fy, D) for r in (5.0, 10.0, 20.0)]
    assert s[1] / s[0] == pytest.approx(4.0, rel=0.02)
    assert s[2] / s[1] == pytest.approx(4.0, rel=0.02)
    assert s[1] == pytest.approx(10.0 ** 2 * sigma_d / (K.fy * D), rel=0.02)


def test_range_sigma_matches_monte_carlo():
    rng = np.random.default_rng(0)
    uvd = np.array([400.0, 150.0, sphere_image_diameter(K, D, 8.0)])
    cov = np.diag([0.3, 0.3, 0.6]) ** 2
    est = estimate_ball(K, 0.0, uvd, cov, D)
    samples = uvd + rng.normal(0.0, 1.0, (4000, 3)) * np.sqrt(np.diag(cov))
    ranges = [np.linalg.norm(ball_in_camera(K, *s, D)) for s in samples]
    assert np.std(ranges) == pytest.approx(est.range_sigma_m, rel=0.06)
    cloud = np.array([ball_in_camera(K, *s, D) for s in samples[:2000]])
    assert np.sqrt(np.diag(np.cov(cloud.T))) == pytest.approx(np.sqrt(np.diag(est.cov_C)), rel=0.1)


def test_world_position_round_trips_through_the_pinhole_model():
    rng = np.random.default_rng(1)
    for _ in range(50):
        R_WC = euler_to_matrix(*rng.uniform(-np.pi, np.pi, 3))
        p_WC = rng.uniform(-20.0, 20.0, 3)
        p_C = np.array([rng.uniform(-0.4, 0.4), rng.uniform(-0.3, 0.3), 1.0]) * rng.uniform(0.6, 40.0)
        p_W = R_WC @ p_C + p_WC
        uvd = sphere_image_circle(K, R_WC, p_WC, p_W, D)
        est = estimate_ball(K, 2.0, uvd, np.eye(3) * 0.25, D, R_WC=R_WC, p_WC=p_WC)
        assert np.linalg.norm(est.p_W - p_W) < 1e-6 * np.linalg.norm(p_C)
        assert project(K, R_WC, p_WC, est.p_W)[:2] == pytest.approx(project(K, R_WC, p_WC, p_W)[:2], abs=1e-6)
        assert est.range_m == pytest.approx(np.linalg.norm(p_C), rel=1e-9)
        assert est.cov_W == pytest.approx(R_WC @ est.cov_C @ R_WC.T)


def _silhouette(p_C: np.ndarray, n: int = 720) -> np.ndarray:
    """Points of the sphere's rim as the camera sees it: the circle where the tangent cone from
    the camera centre touches the sphere."""
    dist, R = np.linalg.norm(p_C), D / 2
    e = p_C / dist
    a = np.cross(e, [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(e, a)
    s = np.linspace(0.0, 2 * np.pi, n, endpoint=False)[:, None]
    return p_C * (1 - R * R / dist ** 2) + R * np.sqrt(1 - R * R / dist ** 2) * (np.cos(s) * a + np.sin(s) * b)


def _circle_fit(xy: np.ndarray) -> np.ndarray:
    x, y = xy.T
    sol, *_ = np.linalg.lstsq(np.column_stack([x, y, np.ones_like(x)]), x * x + y * y, rcond=None)
    cx, cy = sol[0] / 2, sol[1] / 2
    return np.array([cx, cy, 2 * np.sqrt(sol[2] + cx * cx + cy * cy)])


def test_off_axis_ball_is_placed_at_its_range():
    # A ball at 1.5 m near the image corner: its image is an ellipse, elongated radially.
    p_C = np.array([0.55, 0.4, 1.3])
    uvd = _circle_fit(project(K, np.eye(3), np.zeros(3), _silhouette(p_C))[:, :2])
    assert uvd == pytest.approx(sphere_image_circle(K, np.eye(3), np.zeros(3), p_C, D), rel=2e-3)
    r = np.linalg.norm(p_C)
    assert np.linalg.norm(ball_in_camera(K, *uvd, D) - p_C) < 0.005 * r
    # Reading the circle as if it were on the axis places the ball several per cent off.
    naive = pixel_ray(K, uvd[0], uvd[1]) * range_from_diameter(uvd[2], K.fy, D)
    assert np.linalg.norm(naive - p_C) > 0.05 * r


def test_range_rate_from_the_track():
    # Closing at 2 m/s on the axis: dd = 2 f tan... differentiated numerically.
    r, v = 4.0, -2.0
    d = sphere_image_diameter(K, D, r)
    dd = (sphere_image_diameter(K, D, r + 1e-4 * v) - sphere_image_diameter(K, D, r - 1e-4 * v)) / 2e-4
    track = BallTrack(t=3.0, track_id=7, state=TrackState.CONFIRMED, u=K.cx, v=K.cy, d=d, du=0.0, dv=0.0,
                      dd=dd, covariance=np.eye(6) * 0.25)
    est = estimate_from_track(K, track, D)
    assert est.t == 3.0 and est.p_W is None
    assert est.range_m == pytest.approx(r, rel=1e-9)
    assert est.range_rate_mps == pytest.approx(v, rel=1e-3)
    assert est.p_C == pytest.approx([0.0, 0.0, r], abs=1e-9)


@pytest.mark.parametrize("d", [0.0, -3.0, float("nan")])
def test_impossible_diameter_is_an_error(d):
    with pytest.raises(InvalidStateError):
        range_from_diameter(d, K.fy, D)
    with pytest.raises(InvalidStateError):
        ball_in_camera(K, 320.0, 240.0, d, D)


@pytest.mark.parametrize("pitch_deg, yaw_deg", [(20.0, 0.0), (-15.0, 10.0), (35.0, -25.0)])
def test_a_turned_camera_sees_the_sphere_as_geometry_images_it(pitch_deg, yaw_deg):
    # A ball 6 m off, 12 degrees right and 30 degrees below a camera's axis, seen again by the
    # camera turned about its centre: the circle that camera would image, not the old circle moved.
    p_C = 6.0 * np.array([np.sin(np.radians(12)), np.sin(np.radians(30)), 1.0]) / np.linalg.norm(
        [np.sin(np.radians(12)), np.sin(np.radians(30)), 1.0])
    R_NC = euler_to_matrix(0.0, np.radians(pitch_deg), np.radians(yaw_deg))
    before = sphere_image_circle(K, np.eye(3), np.zeros(3), p_C, D)
    after = sphere_image_circle(K, np.eye(3), np.zeros(3), R_NC @ p_C, D)
    got = rotated_image_circle(K, *before, R_NC)
    assert got == pytest.approx(after, abs=0.02)
    assert np.linalg.norm(ball_in_camera(K, *got, D)) == pytest.approx(6.0, rel=1e-3)


def test_a_sphere_behind_the_turned_camera_is_an_error():
    with pytest.raises(InvalidStateError):
        rotated_image_circle(K, K.cx, K.cy, 20.0, euler_to_matrix(0.0, np.pi, 0.0))


def test_a_sphere_reaching_ninety_degrees_off_the_turned_cameras_axis_is_an_error_not_a_nan():
    # A ball 0.6 m ahead (8.6 deg of angular radius), the camera turned 85 deg away from it: its
    # cone reaches past 90 deg, where no ellipse images it (collaborative_decoys 16 and 58 ended
    # in a NaN detection).
    uvd = sphere_image_circle(K, np.eye(3), np.zeros(3), np.array([0.0, 0.0, 0.6]), D)
    with pytest.raises(InvalidStateError):
        rotated_image_circle(K, *uvd, euler_to_matrix(0.0, np.radians(85.0), 0.0))

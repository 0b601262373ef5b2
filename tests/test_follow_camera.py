"""The video's follow view: its framing keeps the grabber, the ball and the rest in the picture,
its springs glide without overshoot or jumps, its eye stays above the ground, and in a real run
it shows the ball far larger than the fixed wide view does."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from aircatch.config import load_scenario
from aircatch.experiments.follow_camera import (
    CLOSE_ENTER_M, CLOSE_EXIT_M, FRAMED_RADIUS_M, MARGIN_FRAC, MIN_DISTANCE_M, MIN_EYE_HEIGHT_M,
    FollowCamera, SpectatorScene, bounds_centre, choose_shot, critically_damped, fit_distance, is_close,
    keep_eye_above)
from aircatch.experiments.mission_run import CameraMode, MissionRun
from aircatch.experiments.run_outputs import RunRecorder
from aircatch.geometry.orbit_camera import OrbitView, orbit_pose, orbit_rotation
from aircatch.geometry.pinhole import intrinsics_from_fovy, project, sphere_image_circle

K = intrinsics_from_fovy(640, 480, 55.0)
FPS = 15.0


def _in_image(view: OrbitView, points_W: np.ndarray, keep: float = 1.0) -> np.ndarray:
    """Which points project inside the central ``keep`` fraction of the image, in front."""
    R, p = orbit_pose(view)
    u, v, z = project(K, R, p, np.atleast_2d(points_W)).T
    return (z > 0) & (np.abs(u - K.cx) <= keep * K.cx) & (np.abs(v - K.cy) <= keep * K.cy)


def _scene(grabber, ball, heading=0.0, hanging=True, others=()) -> SpectatorScene:
    grabber, ball = np.asarray(grabber, float), np.asarray(ball, float)
    basket = grabber + 0.6 * np.array([math.cos(heading), math.sin(heading), 0.0])
    return SpectatorScene(grabber_W=grabber, grabber_heading_rad=heading, basket_W=basket, ball_W=ball,
                          target_W=ball + [0.0, 0.0, 1.6], others_W=np.array(others, float).reshape(-1, 3),
                          ball_hanging=hanging)


def test_orbit_pose_is_mujocos_free_camera():
    # MuJoCo's mjv_updateCamera: forward (cos el cos az, cos el sin az, sin el), up orthogonal.
    az, el = math.radians(30.0), math.radians(-15.0)
    R = orbit_rotation(az, el)
    assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) > 0
    assert np.allclose(R[:, 2], [0.8365163, 0.4829629, -0.2588190], atol=1e-6)
    # Image upright: down is below the horizon's plane, right is level.
    assert R[2, 1] < 0 and abs(R[2, 0]) < 1e-12
    _, eye = orbit_pose(OrbitView(np.array([1.0, 2.0, 3.0]), 5.0, az, el))
    assert np.allclose(eye, np.array([1.0, 2.0, 3.0]) - 5.0 * R[:, 2])


def test_fit_distance_frames_every_body_whole_and_no_farther_than_needed():
    rng = np.random.default_rng(0)
    tan_x, tan_y = (1 - MARGIN_FRAC) * K.cx / K.fx, (1 - MARGIN_FRAC) * K.cy / K.fy
    for _ in range(200):
        pts = rng.uniform([-15, -15, 0.5], [15, 15, 12], size=(int(rng.integers(2, 7)), 3))
        lookat = pts.mean(axis=0) + rng.normal(0.0, 1.0, 3)
        az, el = rng.uniform(-math.pi, math.pi), rng.uniform(math.radians(-60), math.radians(-5))
        d = fit_distance(pts, lookat, az, el, K)
        view = OrbitView(lookat, d, az, el)
        R, eye = orbit_pose(view)
        # The sphere round each point, sampled on its rim across the view, inside the kept image.
        rim = np.vstack([pts + s * FRAMED_RADIUS_M * R[:, i] for i in (0, 1) for s in (-1, 1)])
        assert _in_image(view, rim, keep=1 - MARGIN_FRAC + 1e-9).all()
        # Least: from a little nearer, a body touches the margin (or the minimum distance holds).
        if d > MIN_DISTANCE_M + 1e-9:
            p_C = (pts - (lookat - 0.97 * d * R[:, 2])) @ R
            sec_x, sec_y = math.hypot(1, tan_x), math.hypot(1, tan_y)
            over = ((np.abs(p_C[:, 0]) + FRAMED_RADIUS_M * sec_x > tan_x * p_C[:, 2])
                    | (np.abs(p_C[:, 1]) + FRAMED_RADIUS_M * sec_y > tan_y * p_C[:, 2]))
            assert over.any()


def test_points_behind_the_look_at_point_are_brought_in_front():
    # Looking along +x at the first point, the second 20 m behind it: the camera backs off past it.
    pts = np.array([[0.0, 0.0, 5.0], [-20.0, 0.0, 5.0]])
    el = math.radians(-20.0)
    d = fit_distance(pts, pts[0], 0.0, el, K)
    assert d > 20.0 and _in_image(OrbitView(pts[0], d, 0.0, el), pts).all()


def test_spring_reaches_a_step_without_overshoot_or_a_jump():
    dt, tau = 1.0 / FPS, 0.6
    x, v, xs = 0.0, 0.0, []
    for _ in range(int(6 * tau * FPS)):
        x, v = critically_damped(x, v, 10.0, tau, dt)
        xs.append(x)
    xs = np.array(xs)
    assert np.all(np.diff(xs) >= 0) and xs.max() <= 10.0
    assert xs[-1] > 9.99
    # The first frame after the step moves a few percent of it: velocity starts from rest.
    assert xs[0] < 0.05 * 10.0
    # Exact over any step: one long step lands where many short ones do.
    one, _ = critically_damped(0.0, 0.0, 10.0, tau, 1.0)
    many = (0.0, 0.0)
    for _ in range(1000):
        many = critically_damped(*many, 10.0, tau, 1e-3)
    assert one == pytest.approx(many[0], rel=1e-9)


def test_close_shot_has_hysteresis():
    near = _scene([0, 0, 6], [CLOSE_ENTER_M - 0.5, 0, 6])
    between = _scene([0, 0, 6], [0.5 * (CLOSE_ENTER_M + CLOSE_EXIT_M), 0, 6])
    far = _scene([0, 0, 6], [CLOSE_EXIT_M + 0.5, 0, 6])
    assert is_close(near, False) and not is_close(between, False)
    assert is_close(between, True) and not is_close(far, True)


def _approach(n_frames: int, heading_of=lambda t: 0.0):
    """A grabber taking off and flying at a hovering ball at 1.4 m/s, a tracker off to the side."""
    ball = np.array([30.0, 5.0, 6.5])
    for i in range(n_frames):
        t = i / FPS
        g = np.array([min(1.4 * t, 29.4), 5.0 * min(1.0, t / 20.0), min(0.4 + t, 6.5)])
        yield t, _scene(g, ball, heading=heading_of(t), hanging=t < 22.0, others=[[10.0, -15.0, 12.0]])


def test_follow_view_keeps_the_action_in_frame_glides_and_closes_in():
    cam, views, scenes, raw = FollowCamera(K), [], [], []
    for _, s in _approach(int(25 * FPS)):
        views.append(cam.update(s, 1.0 / FPS))
        scenes.append(s)
        # What an unsmoothed camera would do: frame the shot at once.
        shot = choose_shot(s, cam.close)
        centre = bounds_centre(shot.points_W)
        raw.append((*centre, fit_distance(shot.points_W, centre, shot.azimuth_rad, shot.elevation_rad, K)))
    for view, s in zip(views, scenes):
        assert _in_image(view, np.array([s.grabber_W, s.ball_W])).all()
        assert orbit_pose(view)[1][2] >= MIN_EYE_HEIGHT_M - 1e-9
    assert views[0].distance_m > 15.0 and views[-1].distance_m < 2 * MIN_DISTANCE_M
    # Where the shot closes in (the tracker leaves it) and where the ball leaves its rod (the
    # target drone does), the unsmoothed framing jumps; the view glides.
    raw = np.array(raw)
    d = np.array([v.distance_m for v in views])
    lookat = np.array([v.lookat_W for v in views])
    raw_zoom = np.abs(np.diff(raw[:, 3])) / raw[1:, 3]
    raw_pan = np.linalg.norm(np.diff(raw[:, :3], axis=0), axis=1)
    assert raw_zoom.max() > 0.5 and raw_pan.max() > 5.0
    assert (np.abs(np.diff(d)) / d[1:]).max() < 0.1 * raw_zoom.max()
    assert np.linalg.norm(np.diff(lookat, axis=0), axis=1).max() < 0.2 * raw_pan.max()
    # Determinism: the same scenes give the same views.
    again = FollowCamera(K)
    assert all(np.array_equal(again.update(s, 1.0 / FPS).lookat_W, v.lookat_W) for s, v in zip(scenes, views))


def test_follow_view_turns_the_short_way_round():
    cam = FollowCamera(K)
    # The grabber yaws steadily through +-180 deg: the view's azimuth follows without a spin.
    azimuths = [cam.update(s, 1.0 / FPS).azimuth_rad
                for _, s in _approach(int(8 * FPS), heading_of=lambda t: math.radians(170.0 + 3.0 * t))]
    steps = np.abs(np.angle(np.exp(1j * np.diff(azimuths))))
    assert steps.max() < math.radians(5.0)


def test_eye_stays_above_the_ground():
    # Looking up at a point on the ground would put the eye under it.
    view = keep_eye_above(OrbitView(np.array([0.0, 0.0, 0.2]), 6.0, 0.0, math.radians(10.0)))
    assert orbit_pose(view)[1][2] == pytest.approx(MIN_EYE_HEIGHT_M)
    high = OrbitView(np.array([0.0, 0.0, 8.0]), 6.0, 0.0, math.radians(-15.0))
    assert keep_eye_above(high) == high


def _red_pixels(image: np.ndarray) -> np.ndarray:
    hsv = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2HSV)
    return ((hsv[..., 0] < 10) | (hsv[..., 0] > 170)) & (hsv[..., 1] > 120) & (hsv[..., 2] > 50)


@pytest.mark.slow
def test_run_video_follows_the_capture(tmp_path):
    # Trial 0 of the static experiment is captured at 16.8 s; at 15 s the grabber is in its
    # approach, 2-3 m from the ball.
    run = MissionRun(load_scenario("static", seed=0), camera=CameraMode.MODEL)
    while run.t < 15.0:
        run.step()
    # The follow view's pose is the pinhole the geometry says (MuJoCo's free camera, the chase
    # view's field of view): the ball's red blob, off the image centre, is where and as large as
    # its projection says.
    ball = run.sim.world.ball_position()
    frame = run.rig.render_orbit(OrbitView(ball + [0.5, -0.4, 0.3], 4.0, math.radians(40.0), math.radians(-15.0)))
    ys, xs = np.nonzero(_red_pixels(frame.image))
    u, v, d = sphere_image_circle(frame.intrinsics, frame.R_WC, frame.p_W, ball,
                                  run.scenario.target.rod.ball_diameter_m)
    assert abs(u - frame.intrinsics.cx) > 50 and abs(v - frame.intrinsics.cy) > 20
    assert abs(xs.mean() - u) < 1.5 and abs(ys.mean() - v) < 1.5
    assert len(xs) == pytest.approx(math.pi / 4 * d * d, rel=0.25)
    # A few frames of the run's own video: the ball is many times larger in the main (follow)
    # view than in the wide tile, which is drawn at half size (a pixel there is four of the
    # view's); at full size the wide view shows it a few pixels across.
    rec = RunRecorder(tmp_path, mcap=False)
    for _ in range(5):
        run.step()
        rec(run)
    rec.finish(run.result(wall_s=0.0))
    cap = cv2.VideoCapture(str(tmp_path / "mission.mp4"))
    ok, last = cap.read()
    while ok:
        ok, img = cap.read()
        last = img if ok else last
    red = _red_pixels(cv2.cvtColor(last, cv2.COLOR_BGR2RGB))
    main, wide = red[:480, :640].sum(), red[:240, 640:960].sum()
    assert main > 50 and main > 10 * 4 * wide

"""Ball-and-drone cascade on painted frames with given drone boxes: the hanging-point geometry,
picking the ball that belongs to the drone, the search below the drone for a ball too small for
the full-frame pass, and the fast path that never runs the drone detector."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from aircatch.errors import FrameError
from aircatch.geometry.pinhole import intrinsics_from_fovy
from aircatch.messages import BallDetection
from aircatch.perception.cascade import (BallCascade, CascadeParams, association_cost,
                                         hanging_point, pick_by_drones)
from aircatch.perception.drone_detector import DroneDetection

K = intrinsics_from_fovy(640, 480, 43.3)
P = CascadeParams()


class GivenDrones:
    """A drone detector that returns the boxes it is given and counts its calls."""

    def __init__(self, boxes=()):
        self.boxes = list(boxes)
        self.calls = 0

    def detect(self, image, t=None):
        self.calls += 1
        return [DroneDetection(t, *b, 0.9) for b in self.boxes]


def drone_box(p_C: np.ndarray) -> tuple[float, float, float, float]:
    """Box (px, pixel edges) of a drone P.drone_width_m wide and a quarter as tall at p_C."""
    u, v = K.fx * p_C[0] / p_C[2] + K.cx, K.fy * p_C[1] / p_C[2] + K.cy
    w = K.fx * P.drone_width_m / p_C[2]
    return (u - w / 2 + 0.5, v - w / 8 + 0.5, u + w / 2 + 0.5, v + w / 8 + 0.5)


def ball_circle(p_C: np.ndarray) -> tuple[float, float, float]:
    r = float(np.linalg.norm(p_C))
    return (K.fx * p_C[0] / p_C[2] + K.cx, K.fy * p_C[1] / p_C[2] + K.cy,
            2 * K.fy * math.tan(math.asin(0.09 / r)))


def det(u, v, d, score=0.95) -> BallDetection:
    return BallDetection(0.0, u, v, d, score, False, np.eye(2) * 0.1, 0.3)


def frame(balls=(), seed=0) -> np.ndarray:
    """Sky-blue frame with noise and shaded red discs (u, v, d), drawn 4x supersampled."""
    rng = np.random.default_rng(seed)
    ss = 4
    big = np.zeros((480 * ss, 640 * ss, 3), np.float32)
    big[:] = (120, 165, 225)
    for u, v, d in balls:
        c = (int(round((u + 0.5) * ss * 16 - 8)), int(round((v + 0.5) * ss * 16 - 8)))
        cv2.circle(big, c, int(round(d / 2 * ss * 16)), (200, 15, 15), cv2.FILLED, cv2.LINE_8, shift=4)
    img = cv2.resize(big, (640, 480), interpolation=cv2.INTER_AREA)
    return np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)


def test_hanging_point_is_the_rod_length_below_the_drone_for_a_level_camera():
    p_D = np.array([0.5, -1.0, 12.0])
    hp = hanging_point(np.array(drone_box(p_D)), K, P)
    u, v, d = ball_circle(p_D + np.array([0.0, P.hang_length_m, 0.0]))
    assert hp.u == pytest.approx(u, abs=0.2) and hp.v == pytest.approx(v, abs=0.2)
    assert hp.d == pytest.approx(d, rel=0.01)
    # The rod's image: about 3.2 drone-box widths for a Mavic with its propellers.
    w = drone_box(p_D)[2] - drone_box(p_D)[0]
    assert (hp.v - (drone_box(p_D)[1] + drone_box(p_D)[3]) / 2 + 0.5) / w == pytest.approx(
        P.hang_length_m / P.drone_width_m, rel=0.01)


def test_hanging_point_follows_gravity_in_a_rolled_camera():
    roll = math.radians(30.0)
    down_C = np.array([math.sin(roll), math.cos(roll), 0.0])  # image rolled: down is to the right
    p_D = np.array([0.0, -0.5, 10.0])
    hp = hanging_point(np.array(drone_box(p_D)), K, P, down_C)
    u, v, _ = ball_circle(p_D + P.hang_length_m * down_C)
    assert hp.u == pytest.approx(u, abs=0.3) and hp.v == pytest.approx(v, abs=0.3)
    assert hp.u > K.cx + 10  # not straight below


def test_the_ball_under_the_drone_wins_over_a_decoy_of_the_same_size():
    p_D = np.array([-1.0, -1.5, 15.0])
    box = np.array(drone_box(p_D))
    real = det(*ball_circle(p_D + np.array([0.3, P.hang_length_m, 0.2])))  # swinging a little
    decoy = det(real.u + 90.0, real.v + 30.0, real.diameter_px)
    chosen, rest = pick_by_drones([decoy, real], [box], K, P)
    assert chosen == [real] and rest == [decoy]
    # A ball at the right place but three times the size expected does not belong to the drone.
    big = det(real.u, real.v, 3 * real.diameter_px)
    assert not math.isfinite(association_cost(big, hanging_point(box, K, P), P))
    # Two drones, two balls: each keeps its own.
    p_D2 = np.array([2.0, -1.0, 25.0])
    box2 = np.array(drone_box(p_D2))
    real2 = det(*ball_circle(p_D2 + np.array([0.0, P.hang_length_m, 0.0])))
    chosen, rest = pick_by_drones([real2, decoy, real], [box, box2], K, P)
    assert len(chosen) == 2 and real in chosen and real2 in chosen and rest == [decoy]


def test_fast_path_runs_the_drone_detector_only_when_needed():
    p_D = np.array([0.0, -1.8, 12.0])
    real = ball_circle(p_D + np.array([0.0, P.hang_length_m, 0.0]))
    decoy = (real[0] - 150.0, real[1] + 60.0, real[2])
    drones = GivenDrones([drone_box(p_D)])
    cascade = BallCascade(drone_detector=drones)
    # One ball: the drone detector does not run.
    r = cascade.process(frame([real]), K, t=1.0)
    assert len(r.detections) == 1 and not r.drone_ran and drones.calls == 0
    assert r.detections[0].t == 1.0
    # Two balls: it runs, and the drone's own ball is the only one kept.
    r = cascade.process(frame([real, decoy]), K)
    assert r.drone_ran and drones.calls == 1
    assert len(r.detections) == 1 and abs(r.detections[0].u - real[0]) < 0.5
    assert len(r.rejected) == 1 and abs(r.rejected[0].u - decoy[0]) < 0.5
    assert r.drone_boxes[0][:4] == pytest.approx(drone_box(p_D))
    # No drone in view: both balls, in the detector's order.
    r = BallCascade(drone_detector=GivenDrones()).process(frame([real, decoy]), K)
    assert r.drone_ran and len(r.detections) == 2
    # Without a drone detector: the ball detector alone.
    r = BallCascade().process(frame([real, decoy]), K)
    assert not r.drone_ran and len(r.detections) == 2 and r.drone_boxes == ()


@pytest.mark.parametrize("distance", [30.0, 40.0])
def test_a_ball_too_small_for_the_full_frame_search_is_found_below_the_drone(distance):
    p_D = np.array([1.0, -1.0, distance])
    real = ball_circle(p_D + np.array([0.2, P.hang_length_m, 0.0]))
    assert real[2] < 4.0
    img = frame([real, (100.0, 400.0, real[2])])  # and a red speck far from any drone
    cascade = BallCascade(drone_detector=GivenDrones([drone_box(p_D)]))
    assert cascade.ball.detect(img) == []
    r = cascade.process(img, K)
    assert r.drone_ran and len(r.rois) == 1
    assert len(r.detections) == 1
    b = r.detections[0]
    assert math.hypot(b.u - real[0], b.v - real[1]) < 0.5
    assert b.diameter_px == pytest.approx(real[2], rel=0.2)


def test_corrupt_and_empty_frames():
    cascade = BallCascade(drone_detector=GivenDrones())
    for bad in (None, np.zeros((0, 640, 3), np.uint8), np.zeros((480, 640), np.uint8),
                np.full((480, 640, 3), np.nan, np.float32)):
        with pytest.raises(FrameError):
            cascade.process(bad, K)
    r = cascade.process(np.zeros((480, 640, 3), np.uint8), K)
    assert r.detections == () and r.drone_ran

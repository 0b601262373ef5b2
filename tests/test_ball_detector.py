"""Ball detector on synthetic frames: shaded red discs at known sub-pixel centres, drawn by
supersampling over a sky/ground gradient with noise, plus the occluders and decoys the detector
must cope with."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from aircatch.errors import FrameError
from aircatch.perception.ball_detector import BallDetector, BallDetectorParams

H, W = 480, 640
RED = np.array([217.0, 13.0, 13.0])  # RGB of the simulator's ball colour (0.85, 0.05, 0.05)
ROD = np.array([40.0, 40.0, 45.0])


def background(rng: np.random.Generator) -> np.ndarray:
    """Float RGB sky over ground, horizon at 55 % of the height."""
    y = np.linspace(0.0, 1.0, H)[:, None, None]
    sky = np.array([110, 160, 230]) * (1 - 0.4 * y) + np.array([200, 215, 235]) * 0.4 * y
    ground = np.array([95, 120, 60]) + (y - 0.55) * np.array([60, 30, 10])
    return np.where(y < 0.55, sky, ground) * np.ones((1, W, 1)) + rng.normal(0, 3.0, (H, W, 3))


def draw_ball(img: np.ndarray, u: float, v: float, d: float, color: np.ndarray = RED, ss: int = 4) -> None:
    """Lambert-shaded disc of diameter d centred at (u, v), anti-aliased by ss x ss supersampling."""
    r = d / 2
    xa, xb = max(int(np.floor(u - r)) - 1, 0), min(int(np.ceil(u + r)) + 2, W)
    ya, yb = max(int(np.floor(v - r)) - 1, 0), min(int(np.ceil(v + r)) + 2, H)
    if xb <= xa or yb <= ya:
        return
    off = (np.arange(ss) + 0.5) / ss - 0.5
    X, Y = np.meshgrid((np.arange(xa, xb)[:, None] + off).ravel(), (np.arange(ya, yb)[:, None] + off).ravel())
    dx, dy = (X - u) / r, (Y - v) / r
    inside = dx * dx + dy * dy <= 1.0
    nz = -np.sqrt(np.clip(1 - dx * dx - dy * dy, 0, 1))
    light = np.array([-0.4, -0.6, -0.7]) / np.linalg.norm([-0.4, -0.6, -0.7])
    shade = 0.35 + 0.65 * np.clip(dx * light[0] + dy * light[1] + nz * light[2], 0, 1)
    h, w = yb - ya, xb - xa
    alpha = inside.reshape(h, ss, w, ss).mean(axis=(1, 3))
    col = (shade[..., None] * color * inside[..., None]).reshape(h, ss, w, ss, 3).mean(axis=(1, 3))
    img[ya:yb, xa:xb] = img[ya:yb, xa:xb] * (1 - alpha[..., None]) + col


def to_u8(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return np.clip(np.round(img + rng.normal(0, 2.0, img.shape)), 0, 255).astype(np.uint8)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


@pytest.fixture(scope="module")
def detector() -> BallDetector:
    return BallDetector()


def test_size_sweep_recall_centre_and_diameter(detector, rng):
    errors_c, n_missed = [], 0
    for d in [6, 8, 10, 14, 20, 30, 45, 70, 100, 140, 200]:
        for _ in range(5):
            u, v = rng.uniform(d / 2 + 3, W - d / 2 - 3), rng.uniform(d / 2 + 3, H - d / 2 - 3)
            img = background(rng)
            draw_ball(img, u, v, d)
            dets = detector.detect(to_u8(img, rng), t=1.5)
            if len(dets) != 1:
                n_missed += 1
                continue
            b = dets[0]
            errors_c.append(np.hypot(b.u - u, b.v - v))
            assert abs(b.diameter_px - d) <= 0.75 + 0.02 * d, (d, b.diameter_px)
            assert b.t == 1.5 and not b.border_cut and 0.8 < b.score <= 1.0
    assert n_missed == 0
    assert np.median(errors_c) < 0.3  # sub-pixel
    assert np.max(errors_c) < 1.0


@pytest.mark.parametrize("u, v, d", [(0.0, 200.0, 60.0), (-20.0, 200.0, 80.0), (640.0, 100.0, 100.0),
                                     (300.0, 470.0, 50.0), (10.0, 10.0, 40.0), (320.0, -40.0, 150.0)])
def test_ball_cut_by_the_border(detector, rng, u, v, d):
    img = background(rng)
    draw_ball(img, u, v, d)
    dets = detector.detect(to_u8(img, rng))
    assert len(dets) == 1
    b = dets[0]
    assert b.border_cut
    assert np.hypot(b.u - u, b.v - v) < 1.0
    assert abs(b.diameter_px - d) < 0.02 * d
    assert b.cov_uv[0, 0] > 0.0


@pytest.mark.parametrize("d", [30.0, 80.0, 200.0])
@pytest.mark.parametrize("through", [True, False])
def test_ball_behind_a_thin_dark_rod(detector, rng, d, through):
    u, v = 300.3, 250.6
    img = background(rng)
    draw_ball(img, u, v, d)
    width = max(2, int(round(d / 15)))  # 12 mm rod on an 18 cm ball
    bottom = int(v + d / 2 + 20) if through else int(v)
    img[:bottom, int(u - width / 2):int(u - width / 2) + width] = ROD
    dets = detector.detect(to_u8(img, rng))
    assert len(dets) == 1
    assert np.hypot(dets[0].u - u, dets[0].v - v) < 1.0
    assert abs(dets[0].diameter_px - d) < 0.02 * d


def test_red_things_that_are_not_round_are_rejected(detector, rng):
    img = background(rng)
    img[100:160, 100:160] = RED  # a red box
    img[300:340, 380:500] = RED  # an elongated box
    img[400:, :] = RED * 0.8  # a big red roof cut by the image border
    yy, xx = np.mgrid[:H, :W]
    img[((xx - 520) / 60.0) ** 2 + ((yy - 150) / 20.0) ** 2 <= 1] = RED  # a 3:1 ellipse
    img[np.abs(xx - 80) + np.abs(yy - 300) <= 25] = RED  # a box seen corner-on (a diamond)
    assert detector.detect(to_u8(img, rng)) == []
    draw_ball(img, 250.4, 200.2, 40)
    dets = detector.detect(to_u8(img, rng))
    assert len(dets) == 1 and np.hypot(dets[0].u - 250.4, dets[0].v - 200.2) < 0.5


def test_the_decoys_scene_red_roof_beside_a_ball_and_box_at_the_border_are_rejected(detector, rng):
    # Outlines traced from two false detections of `aircatch dataset render decoys --views post`.
    # The roof's corner lies in the small ball's search window: the window's side cut a wedge
    # off it, which was judged as a ball cut by the image border.
    img = background(rng)
    cv2.fillPoly(img, [np.array([[394, 389], [395, 397], [563, 412], [568, 389], [568, 381], [439, 372]])], RED * 0.7)
    draw_ball(img, 387.7, 385.6, 8.3)
    dets = detector.detect(to_u8(img, rng))
    assert len(dets) == 1 and np.hypot(dets[0].u - 387.7, dets[0].v - 385.6) < 0.5
    # The red box entering at the left border: on its short visible arc a free ellipse term
    # followed the box's sides and it passed as a ball 125 px across centred off the image.
    img = background(rng)
    cv2.fillPoly(img, [np.array([[16, 370], [0, 373], [0, 454], [22, 449], [23, 446], [24, 419]])], RED * 0.7)
    assert detector.detect(to_u8(img, rng)) == []


def test_two_balls_give_two_detections_best_first(detector, rng):
    img = background(rng)
    draw_ball(img, 100.2, 100.7, 30)
    draw_ball(img, 400.5, 300.1, 60)
    dets = detector.detect(to_u8(img, rng))
    assert len(dets) == 2
    assert dets[0].score >= dets[1].score
    found = sorted((round(b.u), round(b.v)) for b in dets)
    assert found == [(100, 101), (400, 300)]


def test_empty_black_frame_gives_nothing(detector):
    assert detector.detect(np.zeros((H, W, 3), np.uint8)) == []


def test_colour_order_is_rgb(detector, rng):
    img = background(rng)
    draw_ball(img, 320.0, 240.0, 50, color=RED[::-1].copy())  # a blue ball: red only if read as BGR
    assert detector.detect(to_u8(img, rng)) == []


@pytest.mark.parametrize("frame, words", [
    (None, "None"),
    ([[1, 2, 3]], "numpy"),
    (np.zeros((H, W), np.uint8), "shape"),
    (np.zeros((H, W, 4), np.uint8), "shape"),
    (np.zeros((0, W, 3), np.uint8), "empty"),
    (np.zeros((H, W, 3), np.uint16), "uint16"),
    (np.full((H, W, 3), np.nan, np.float32), "NaN"),
])
def test_corrupt_frames_raise_frame_error(detector, frame, words):
    with pytest.raises(FrameError, match=words):
        detector.detect(frame)


def test_region_of_interest_restricts_the_search(detector, rng):
    img = background(rng)
    draw_ball(img, 100.2, 100.7, 30)
    draw_ball(img, 400.5, 300.1, 60)
    frame = to_u8(img, rng)
    dets = detector.detect(frame, roi=(300, 200, 200, 200))
    assert len(dets) == 1 and np.hypot(dets[0].u - 400.5, dets[0].v - 300.1) < 0.5  # image coordinates
    assert not dets[0].border_cut
    assert detector.detect(frame, roi=(600, 400, 200, 200)) == []
    assert detector.detect(frame, roi=(2000, 2000, 50, 50)) == []
    # A window that cuts the ball: the visible arc still gives the centre.
    cut = detector.detect(frame, roi=(400, 250, 100, 100))
    assert len(cut) == 1 and cut[0].border_cut and np.hypot(cut[0].u - 400.5, cut[0].v - 300.1) < 1.0
    with pytest.raises(ValueError, match="roi"):
        detector.detect(frame, roi=(0, 0, 0, 10))


def test_thresholds_are_parameters(rng):
    img = background(rng)
    draw_ball(img, 320.0, 240.0, 40)
    frame = to_u8(img, rng)
    assert len(BallDetector().detect(frame)) == 1
    # The ball's saturation is about 240: demanding more finds nothing.
    assert BallDetector(BallDetectorParams(sat_min=250)).detect(frame) == []

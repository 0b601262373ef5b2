"""Ball-and-drone cascade (the paper, Sec. 3.1): the drone detector "gives an approximate area
for detecting the ball hanging from it" and "helps resolve ambiguities in case multiple balls or
similar objects are found in the scene".

Per frame:

1. the ball detector searches the whole frame;
2. exactly one ball: done (the fast path; the drone detector does not run);
3. no ball: the drone detector runs, and the ball detector searches again, with thresholds for
   small balls, in the region below each detected drone where a ball on its rod can hang;
4. several balls: the drone detector runs and each drone keeps the ball that fits it best: the
   one closest to the expected hanging point below the drone's box, with an apparent size
   consistent with the box's (best-fitting pairs first).  Balls that fit no drone are dropped,
   and when none fits, the region below each drone is searched as in 3.  When no drone is found
   (or only drones cut by the image border, whose size is unreliable), all balls are returned
   in the detector's order.

Geometry of the hanging point.  A drone box of width w px seen by a camera of focal length f
is at a depth of about ``z = f W / w`` metres (W: the drone's width with propellers).  Its
centre p_D lies on the ray through the box centre at that depth; the ball hangs a length L (rod
plus the offsets to the drone's and the ball's centres) below it, along gravity g_C in camera
axes:
p_B = p_D + L g_C.  The expected image circle of the ball is the projection of p_B with diameter
2 f tan(asin(D / 2 |p_B|)).  A swinging rod moves the ball by up to ``L sin(max_swing)``
around that point; the box width's error (drone yaw, a loose box) moves it along the rod's image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import cv2
import numpy as np

from aircatch.messages import BallDetection, CameraIntrinsics
from aircatch.perception.ball_detector import BallDetector, BallDetectorParams, check_frame


class DroneBoxSource(Protocol):
    """What the cascade needs of a drone detector: boxes in frame pixels (pixel edges: x0 = 0 is
    the left edge of the image) with scores.  :class:`aircatch.perception.drone_detector.DroneDetector`
    is one."""

    def detect(self, image: np.ndarray, t: float | None = None) -> list:
        ...


def _small_ball_params() -> BallDetectorParams:
    # Inside a drone's search region, red blobs are few and the ball may be a few px across:
    # search at full resolution and accept smaller, coarser circles.
    return BallDetectorParams(search_scale=1, min_diameter_px=2.5, min_coverage=0.65,
                              min_fill=0.7, min_score=0.65)


@dataclass(frozen=True)
class CascadeParams:
    """Geometry of the target and the tolerances of the association."""

    # Width of the drone's box in the image, in metres: a DJI Mavic Pro is 0.335 m motor to
    # motor on the diagonal; with its 8.3 in propellers it spans 0.45 m seen along an arm pair
    # and 0.55 m seen along a diagonal, 0.5 m on average over its heading.
    drone_width_m: float = 0.5
    # Drone centre to ball centre (m): 3 cm to the rod's pivot under the body, the 1.5 m rod,
    # the 9 cm ball radius.  About 3.2 box widths.
    hang_length_m: float = 1.62
    ball_diameter_m: float = 0.18
    # Largest swing of the rod from the vertical (deg).
    max_swing_deg: float = 35.0
    # Relative 1-sigma error of the range from the box width (yaw, loose boxes).
    box_range_sigma: float = 0.25
    # Association: 1-sigma of the ball's offset from the hanging point in units of the hang
    # length's image (px per hang length broadside), and of log(d / d_expected).
    sigma_offset: float = 0.35
    sigma_log_size: float = 0.3
    # A ball fits a drone only within these bounds.
    max_size_ratio: float = 2.0
    # Margin added around the search region (px).
    roi_margin_px: float = 6.0
    # Red blobs of at most this size (px) in a search region are taken as balls too small for the
    # shape test (a ball 40 m away is under 3 px across): centre from their centroid, diameter
    # from their area.
    tiny_max_px: float = 6.0
    tiny_min_area_px: int = 2
    tiny_sigma_px: float = 0.6
    # Balls that fit none of the detected drones are dropped (returned as rejected) rather than
    # passed on: with the target drone in view they are decoys.  False trusts a drone box less.
    drop_unfit: bool = True
    # Drone boxes within this distance of the image border (px) are taken as cut by it.
    border_margin_px: float = 1.0
    # Also run the drone detector when exactly one ball is seen, to check that it hangs under a
    # drone (slower; off by default, on in missions: perception/hanging.py needs to know that
    # no drone was found where a lone ball's would be).
    verify_single: bool = False
    small_ball: BallDetectorParams = field(default_factory=_small_ball_params)


@dataclass(frozen=True)
class HangingPoint:
    """Where the ball of a drone box should be: image circle (u, v, d) in px (u, v pixel
    centres), ``scale_px`` the image length of the hang length seen broadside (px), ``hang_px``
    the image distance from the drone's centre to (u, v) and ``axis`` the unit image direction
    of it (the rod's image), and the search window ``roi`` (x, y, w, h) in px."""

    u: float
    v: float
    d: float
    scale_px: float
    hang_px: float
    axis: tuple[float, float]
    roi: tuple[int, int, int, int]


@dataclass(frozen=True)
class CascadeResult:
    """What the cascade found in one frame.

    Attributes
    ----------
    detections : tuple of BallDetection, best first.
    drone_boxes : tuple of (x0, y0, x1, y1, score) (px, pixel edges), empty when the drone
        detector did not run.
    drone_ran : whether the drone detector ran on this frame.
    rois : search windows (x, y, w, h) searched below drones.
    rejected : ball detections dropped because they fit no detected drone.
    """

    detections: tuple
    drone_boxes: tuple = ()
    drone_ran: bool = False
    rois: tuple = ()
    rejected: tuple = ()


def hanging_point(box: np.ndarray, K: CameraIntrinsics, p: CascadeParams,
                  down_C: np.ndarray | None = None) -> HangingPoint:
    """Expected image circle of the ball below a drone box (x0, y0, x1, y1) in px (edges).

    ``down_C`` is gravity's direction in camera axes (unit (3,)); None means a level camera
    (image down).
    """
    x0, y0, x1, y1 = (float(a) for a in box[:4])
    w = max(x1 - x0, 1.0)
    g = np.array([0.0, 1.0, 0.0]) if down_C is None else np.asarray(down_C, float) / np.linalg.norm(down_C)
    uc, vc = 0.5 * (x0 + x1) - 0.5, 0.5 * (y0 + y1) - 0.5  # pixel-centre coordinates
    # The box width gives the drone's depth, z = f W / w, and its centre the ray to it.
    z_D = K.fx * p.drone_width_m / w
    p_D = np.array([(uc - K.cx) / K.fx, (vc - K.cy) / K.fy, 1.0]) * z_D
    p_B = p_D + p.hang_length_m * g
    if p_B[2] < 0.05:  # the hanging point is behind the camera: look straight down the rod
        p_B[2] = 0.05
    ue, ve = K.fx * p_B[0] / p_B[2] + K.cx, K.fy * p_B[1] / p_B[2] + K.cy
    dist = float(np.linalg.norm(p_B))
    de = 2.0 * K.fy * math.tan(math.asin(min(0.5 * p.ball_diameter_m / dist, 1.0)))
    scale = K.fx * p.hang_length_m / z_D
    # Search region: the swing circle around the hanging point, stretched towards and away
    # from the drone by the range error, plus the ball's own size.
    swing = scale * math.sin(math.radians(p.max_swing_deg))
    hang = math.hypot(ue - uc, ve - vc)
    half = swing + 2.0 * p.box_range_sigma * hang + de + p.roi_margin_px
    xa, xb = min(ue, uc) - half, max(ue, uc) + half
    ya, yb = min(ve, vc) - half, max(ve, vc) + half
    roi = (int(math.floor(xa)), int(math.floor(ya)), int(math.ceil(xb - xa)), int(math.ceil(yb - ya)))
    axis = ((ue - uc) / hang, (ve - vc) / hang) if hang > 1e-6 else (0.0, 1.0)
    return HangingPoint(float(ue), float(ve), float(de), float(scale), float(hang), axis, roi)


def association_cost(det: BallDetection, hp: HangingPoint, p: CascadeParams) -> float:
    """Squared normalised distance of a ball from a drone's hanging point (offset across and
    along the rod's image, and log size); inf outside the bounds: across, beyond the largest
    swing; along, beyond the range error of the box (and the swing's lift); a size ratio above
    ``max_size_ratio``."""
    ratio = det.diameter_px / max(hp.d, 1e-6)
    if not (1.0 / p.max_size_ratio <= ratio <= p.max_size_ratio):
        return math.inf
    du, dv = det.u - hp.u, det.v - hp.v
    along = du * hp.axis[0] + dv * hp.axis[1]  # positive: further from the drone
    across = abs(dv * hp.axis[0] - du * hp.axis[1])
    a = math.radians(p.max_swing_deg)
    slack = max(hp.d, det.diameter_px) + p.roi_margin_px
    range_err = 2.0 * p.box_range_sigma * hp.hang_px
    if across > hp.scale_px * math.sin(a) + slack:
        return math.inf
    if along > range_err + slack or along < -(range_err + hp.scale_px * (1 - math.cos(a)) + slack):
        return math.inf
    s_across = p.sigma_offset * hp.scale_px
    s_along = math.hypot(p.box_range_sigma * hp.hang_px, 0.5 * s_across)
    return (across / s_across) ** 2 + (along / s_along) ** 2 + (math.log(ratio) / p.sigma_log_size) ** 2


def pick_by_drones(dets: list[BallDetection], boxes: list[np.ndarray], K: CameraIntrinsics,
                   p: CascadeParams, down_C: np.ndarray | None = None
                   ) -> tuple[list[BallDetection], list[BallDetection]]:
    """The ball of each drone box (at most one per box, each ball to one box), best-fitting
    first, and the balls that fit none.  Boxes are taken in the order given (best first)."""
    hps = [hanging_point(b, K, p, down_C) for b in boxes]
    pairs = sorted(((association_cost(d, hp, p), i, j) for j, hp in enumerate(hps)
                    for i, d in enumerate(dets)), key=lambda x: x[0])
    used_d, used_b, chosen = set(), set(), []
    for cost, i, j in pairs:
        if not math.isfinite(cost) or i in used_d or j in used_b:
            continue
        used_d.add(i)
        used_b.add(j)
        chosen.append(dets[i])
    rest = [d for i, d in enumerate(dets) if i not in used_d]
    return chosen, rest


class BallCascade:
    """Ball detector, with the drone detector as a second stage when the ball is missing or
    ambiguous.

    Parameters
    ----------
    ball_detector : the colour-and-shape detector (a default one if None).
    drone_detector : anything with ``detect(image) -> list of boxes`` (DroneDetection-like,
        with x0, y0, x1, y1, score); None runs the ball detector only.
    params : CascadeParams
    """

    def __init__(self, ball_detector: BallDetector | None = None,
                 drone_detector: DroneBoxSource | None = None,
                 params: CascadeParams | None = None) -> None:
        self.ball = ball_detector or BallDetector()
        self.drone = drone_detector
        self.params = params or CascadeParams()
        self._small = BallDetector(self.params.small_ball)
        self.n_drone_runs = 0

    def process(self, image: np.ndarray, K: CameraIntrinsics, t: float = 0.0,
                down_C: np.ndarray | None = None) -> CascadeResult:
        """Ball detections of one frame (see the module's description).

        Parameters
        ----------
        image : (H, W, 3) uint8 RGB.
        K : the camera's intrinsics (for the hanging-point geometry).
        t : time of the frame (s).
        down_C : gravity's direction in camera axes, (3,) unit; None for a level camera.

        Raises
        ------
        FrameError
            If the frame is not an (H, W, 3) uint8 array.
        """
        img = check_frame(image)
        dets = self.ball.detect(img, t)
        p = self.params
        if self.drone is None or (len(dets) == 1 and not p.verify_single):
            return CascadeResult(tuple(dets))
        drones = self.drone.detect(img, t)
        self.n_drone_runs += 1
        drone_boxes = tuple((float(d.x0), float(d.y0), float(d.x1), float(d.y1), float(d.score))
                            for d in drones)
        # A box cut by the image border has the wrong width, hence the wrong range and hanging
        # point: such drones are reported but not used.
        H, W = img.shape[:2]
        boxes = [np.array(b[:4]) for b in drone_boxes
                 if b[0] > p.border_margin_px and b[1] > p.border_margin_px
                 and b[2] < W - p.border_margin_px and b[3] < H - p.border_margin_px]
        if not boxes:
            return CascadeResult(tuple(dets), drone_boxes, True)
        if dets:
            chosen, rest = pick_by_drones(dets, boxes, K, p, down_C)
            if chosen:
                return CascadeResult(tuple(chosen), drone_boxes, True, (), tuple(rest))
            if not p.drop_unfit:
                return CascadeResult(tuple(dets), drone_boxes, True)
        # No ball fits a drone: look for one too small for the full-frame pass below each.
        found, rois = [], []
        for b in boxes:
            hp = hanging_point(b, K, p, down_C)
            rois.append(hp.roi)
            cands = self._small.detect(img, t, roi=hp.roi) + self._tiny(img, t, hp.roi)
            fits = sorted((association_cost(c, hp, p), k) for k, c in enumerate(cands))
            if fits and math.isfinite(fits[0][0]):
                found.append(cands[fits[0][1]])
        return CascadeResult(tuple(found), drone_boxes, True, tuple(rois), tuple(dets))

    def _tiny(self, img: np.ndarray, t: float, roi: tuple[int, int, int, int]) -> list[BallDetection]:
        """Compact red blobs too small for the shape test, inside ``roi``."""
        p, bp = self.params, self.params.small_ball
        x, y, w, h = roi
        xa, ya = max(x, 0), max(y, 0)
        xb, yb = min(x + w, img.shape[1]), min(y + h, img.shape[0])
        if xb - xa < 2 or yb - ya < 2:
            return []
        # RGB read as BGR maps both red hue bands onto one band around blue (as in the detector).
        hsv = cv2.cvtColor(img[ya:yb, xa:xb], cv2.COLOR_BGR2HSV)
        mask = cv2.inRange(hsv, (120 - bp.hue_low_max, bp.sat_min, bp.val_min),
                           (300 - bp.hue_high_min, 255, 255))
        n, _, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
        out = []
        for k in range(1, n):
            bx, by, bw, bh, area = (int(a) for a in stats[k])
            if area < p.tiny_min_area_px or max(bw, bh) > p.tiny_max_px:
                continue
            if max(bw, bh) > 2 * min(bw, bh) or area < 0.45 * bw * bh:
                continue
            if bx == 0 or by == 0 or bx + bw == xb - xa or by + bh == yb - ya:
                continue  # cut by the window: its size is unknown
            s = p.tiny_sigma_px
            out.append(BallDetection(t=t, u=float(cents[k][0]) + xa, v=float(cents[k][1]) + ya,
                                     diameter_px=2.0 * math.sqrt(area / math.pi), score=0.5,
                                     border_cut=False, cov_uv=np.eye(2) * s * s,
                                     diameter_sigma_px=2.0 * s))
        return out

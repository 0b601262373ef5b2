"""The follow view of a run's video: a spectator camera that keeps the grabber and the ball in
frame, from behind and beside the grabber, so that a viewer sees the ball go into the basket.

It reads the world's truth, which DESIGN.md allows for rendering ("true poses serve rendering");
no agent sees it.  Each frame it picks a shot (the points to frame, the direction and the tilt to
look from), aims at the middle of those points and backs off until all of them are inside the
image (:func:`fit_distance`, exact for a pinhole); the look-at point, the distance and both angles
follow their targets through critically damped springs (:func:`critically_damped`), so the view
glides rather than jumps when the shot changes or a body turns.

The camera is MuJoCo's free camera (an ``mjvCamera`` handed to the renderer, see
:class:`aircatch.geometry.orbit_camera.OrbitView`) rather than a mocap camera in the model: it
needs no body in the MJCF, so the physics model and its body indices are those of a run without
video, and it is set by the same four numbers that are smoothed here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from aircatch.geometry.orbit_camera import OrbitView, orbit_rotation
from aircatch.messages import CameraIntrinsics

if TYPE_CHECKING:
    from aircatch.world.world import World

# The shot closes on the grabber and the ball once the grabber is this near the ball (m): at its
# 1.4 m/s closing speed it takes about 9 s from here, time for the view (about a second to settle)
# to close in well before the ball reaches the basket; farther out, a shot of the grabber and the
# ball alone would leave the other UAVs and the target drone out for most of the run.
CLOSE_ENTER_M = 12.0
# ...and widens again beyond this (m): hysteresis, so a grabber hovering near the threshold does
# not pump the zoom in and out.
CLOSE_EXIT_M = 16.0
# The camera looks along the grabber's heading turned by this (rad), so it stands behind and to
# the side of the approach: straight behind, the basket's back hides the ball as it goes in; from
# 60 deg round the ball stays clear of the basket's outline until it is inside, and the viewer
# still looks the way the grabber flies (frames of `aircatch run static --seed 0` looked at).
SIDE_ANGLE_RAD = math.radians(60.0)
# Looking down this much at close range (rad): a little above the basket, so that its rim does
# not cover the ball, with ground behind the UAVs for a sense of height and motion; the target
# drone 1.5 m above the ball stays in the same picture.
CLOSE_ELEVATION_RAD = math.radians(-15.0)
# Looking down this much on the wide shot (rad): UAVs and the target spread over tens of metres
# separate better seen from above than in a line along the view.
WIDE_ELEVATION_RAD = math.radians(-25.0)
# Each framed point is the centre of a body kept whole in the picture, taken as a sphere of this
# radius (m): the grabber's propellers reach 0.38 m from its centre (rotors 0.25 m out, 0.13 m
# props) and its landing gear 0.39 m below; the basket, the ball and the target drone are smaller.
FRAMED_RADIUS_M = 0.45
# Fraction of each half of the image kept free around the framed bodies, for the springs' lag
# behind a moving shot (under a metre at the closing speed, see LOOKAT_SMOOTH_S).
MARGIN_FRAC = 0.2
# Never nearer the look-at point than this (m): the grabber with its arm out spans about 1 m, a
# fifth of the 55 deg view's width from here; nearer, the camera would whip round with every turn.
MIN_DISTANCE_M = 3.5
# A framed point stays at least this far in front of the camera (m), never at the lens.
MIN_DEPTH_M = 1.0
# The eye stays at least this high (m): above the ground and the grabber's landing gear.
MIN_EYE_HEIGHT_M = 1.0
# Smoothing times (s; the spring's rate is 2 / time, Lowe 2004).  The look-at point follows the
# action within about half a second, lagging a steady 1.4 m/s (the grabber's closing speed) by
# under a metre.  The camera backs off faster than it closes in, as a camera operator would: a
# body heading for the edge of the picture is kept in it (backing off makes up for the look-at
# point's lag), and closing in again is unhurried.  The angles are slower still, since a turn of
# the grabber (searching, aligning) swings the whole picture round.
LOOKAT_SMOOTH_S = 0.6
ZOOM_OUT_SMOOTH_S = 0.4
ZOOM_IN_SMOOTH_S = 1.2
ANGLE_SMOOTH_S = 2.0


@dataclass(frozen=True)
class SpectatorScene:
    """What the follow view frames, from the world's truth (m, world).

    ``grabber_W``, ``basket_W`` (its end effector), ``ball_W``, ``target_W`` (the target drone) are
    (3,); ``others_W`` (N, 3) are the other UAVs; ``grabber_heading_rad`` is the yaw of the
    grabber's body x (its basket's side); ``ball_hanging`` whether the ball is still on its rod.
    """

    grabber_W: np.ndarray
    grabber_heading_rad: float
    basket_W: np.ndarray
    ball_W: np.ndarray
    target_W: np.ndarray
    others_W: np.ndarray
    ball_hanging: bool


@dataclass(frozen=True)
class Shot:
    """Points (N, 3) to keep in frame (m, world), and the azimuth and elevation (rad) to look from."""

    points_W: np.ndarray
    azimuth_rad: float
    elevation_rad: float


def scene_from_world(world: World, grabber: str) -> SpectatorScene:
    """The follow view's scene from the world's true poses."""
    s = world.body_state(grabber)
    # R is R_WB row-major: the body x axis in the world is its first column.
    heading = math.atan2(s.R[3], s.R[0])
    others = [world.body_state(n).p for n in world.uav_names if n != grabber]
    return SpectatorScene(
        grabber_W=np.array(s.p), grabber_heading_rad=heading, basket_W=world.ee_pose(grabber)[0],
        ball_W=world.ball_position(), target_W=np.array(world.body_state(world.target_name).p),
        others_W=np.array(others, float).reshape(-1, 3), ball_hanging=bool(world.ball_attached))


def is_close(scene: SpectatorScene, was_close: bool) -> bool:
    """Is the grabber near enough the ball for the close shot (with hysteresis)?"""
    gap = float(np.linalg.norm(scene.ball_W - scene.grabber_W))
    return gap < (CLOSE_EXIT_M if was_close else CLOSE_ENTER_M)


def choose_shot(scene: SpectatorScene, close: bool) -> Shot:
    """The close shot (grabber, basket, ball, and the target drone while the ball hangs from it)
    or the wide one (every UAV, the target drone and the ball), both from behind and beside the
    grabber's heading."""
    if close:
        pts = [scene.grabber_W, scene.basket_W, scene.ball_W]
        if scene.ball_hanging:
            pts.append(scene.target_W)
        points, elevation = np.array(pts), CLOSE_ELEVATION_RAD
    else:
        points = np.vstack([scene.grabber_W, scene.basket_W, scene.ball_W, scene.target_W, scene.others_W])
        elevation = WIDE_ELEVATION_RAD
    return Shot(points, scene.grabber_heading_rad + SIDE_ANGLE_RAD, elevation)


def bounds_centre(points_W: np.ndarray) -> np.ndarray:
    """Centre (3,) of the points' axis-aligned bounding box: the look-at point of a shot, which,
    unlike their mean, does not lean towards where several of them bunch."""
    return 0.5 * (points_W.min(axis=0) + points_W.max(axis=0))


def fit_distance(points_W: np.ndarray, lookat_W: np.ndarray, azimuth_rad: float, elevation_rad: float,
                 K: CameraIntrinsics, margin_frac: float = MARGIN_FRAC,
                 radius_m: float = FRAMED_RADIUS_M) -> float:
    """The least distance from ``lookat_W`` at which a camera looking at it from this azimuth and
    elevation sees a sphere of ``radius_m`` round every point whole, inside the image less
    ``margin_frac`` of each half.

    With camera axes (r, d, f) and eye ``c - D f``, a point p has camera coordinates
    x = (p - c).r, y = (p - c).d, z = (p - c).f + D.  Its sphere is inside the side plane
    x = tan_x z when x + radius sqrt(1 + tan_x^2) <= tan_x z (the plane's distance from p), which
    is linear in D: D >= (|x| + radius sec_x) / tan_x - (p - c).f, likewise for y; and
    D >= MIN_DEPTH_M + radius - (p - c).f keeps it in front.  At least MIN_DISTANCE_M.

    Parameters
    ----------
    points_W : (N, 3) world points (m).
    lookat_W : (3,) the point at the image centre (m).
    K : the view's intrinsics (its principal point near the image centre).
    """
    R = orbit_rotation(azimuth_rad, elevation_rad)
    rel = (np.atleast_2d(points_W) - lookat_W) @ R
    keep = 1.0 - margin_frac
    tan_x = keep * min(K.cx, K.width - 1 - K.cx) / K.fx
    tan_y = keep * min(K.cy, K.height - 1 - K.cy) / K.fy
    need = np.maximum.reduce([(np.abs(rel[:, 0]) + radius_m * math.hypot(1.0, tan_x)) / tan_x,
                              (np.abs(rel[:, 1]) + radius_m * math.hypot(1.0, tan_y)) / tan_y,
                              np.full(len(rel), MIN_DEPTH_M + radius_m)]) - rel[:, 2]
    return max(MIN_DISTANCE_M, float(need.max()))


def critically_damped(x, v, target, smooth_time_s: float, dt: float):
    """One step of a critically damped spring towards ``target``: x'' = -w^2 (x - target) - 2 w x',
    w = 2 / smooth_time_s (Lowe, "Critically Damped Ease-In/Ease-Out Smoothing", Game Programming
    Gems 4, 2004), solved exactly over ``dt`` with the target held:
    x - target = (e0 + (v0 + w e0) t) exp(-w t).  From rest it reaches a step's target without
    overshoot, its velocity continuous (no jump on the step).  Works on floats and arrays alike.

    Returns
    -------
    (x, v) after ``dt``.
    """
    w = 2.0 / smooth_time_s
    e = x - target
    a = v + w * e
    decay = math.exp(-w * dt)
    return target + (e + a * dt) * decay, (v - w * a * dt) * decay


def wrap_angle(a: float) -> float:
    """The angle in (-pi, pi]."""
    return math.pi - (math.pi - a) % (2.0 * math.pi)


def keep_eye_above(view: OrbitView, min_height_m: float = MIN_EYE_HEIGHT_M) -> OrbitView:
    """The view, looking down more where needed so that its eye stays ``min_height_m`` up: the
    eye is at height lookat_z - D sin(el), so sin(el) <= (lookat_z - min_height_m) / D."""
    limit = math.asin(min(1.0, max(-1.0, (float(view.lookat_W[2]) - min_height_m) / view.distance_m)))
    if view.elevation_rad <= limit:
        return view
    return OrbitView(view.lookat_W, view.distance_m, view.azimuth_rad, limit)


class FollowCamera:
    """The follow view over a run: :meth:`update` with each video frame's scene gives the view to
    render.  The same scenes give the same views (no clock, no randomness)."""

    def __init__(self, K: CameraIntrinsics) -> None:
        self.K = K
        self.close = False
        self._lookat: np.ndarray | None = None
        self._lookat_v = np.zeros(3)
        self._distance = self._distance_v = 0.0
        self._azimuth = self._azimuth_v = 0.0
        self._elevation = self._elevation_v = 0.0

    def update(self, scene: SpectatorScene, dt: float) -> OrbitView:
        """The view ``dt`` seconds after the last one, following the scene."""
        self.close = is_close(scene, self.close)
        shot = choose_shot(scene, self.close)
        centre = bounds_centre(shot.points_W)
        if self._lookat is None:
            # The first frame is framed at once: nothing to glide from.
            self._lookat, self._azimuth, self._elevation = centre, shot.azimuth_rad, shot.elevation_rad
            self._distance = fit_distance(shot.points_W, centre, shot.azimuth_rad, shot.elevation_rad, self.K)
        else:
            self._lookat, self._lookat_v = critically_damped(self._lookat, self._lookat_v, centre,
                                                             LOOKAT_SMOOTH_S, dt)
            # Turn the short way round: the target azimuth is taken next to the current one.
            az_target = self._azimuth + wrap_angle(shot.azimuth_rad - self._azimuth)
            self._azimuth, self._azimuth_v = critically_damped(self._azimuth, self._azimuth_v, az_target,
                                                               ANGLE_SMOOTH_S, dt)
            self._elevation, self._elevation_v = critically_damped(self._elevation, self._elevation_v,
                                                                   shot.elevation_rad, ANGLE_SMOOTH_S, dt)
            # Framed around where the camera looks now, not where it is heading: a lagging look-at
            # point is made up for by standing back.
            need = fit_distance(shot.points_W, self._lookat, self._azimuth, self._elevation, self.K)
            zoom_s = ZOOM_OUT_SMOOTH_S if need > self._distance else ZOOM_IN_SMOOTH_S
            self._distance, self._distance_v = critically_damped(self._distance, self._distance_v, need,
                                                                 zoom_s, dt)
        view = OrbitView(self._lookat.copy(), max(MIN_DISTANCE_M, self._distance),
                         wrap_angle(self._azimuth), self._elevation)
        return keep_eye_above(view)

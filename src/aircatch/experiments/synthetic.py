"""Synthetic views of the ball and the target drone, rendered by the simulator with ground truth.

The world is posed kinematically, frame by frame (no physics): the target drone somewhere on its
pattern with some tilt and heading, the rod swung, and one UAV placed so that its camera looks
from a chosen distance and bearing with the ball (or the drone) at a chosen place in the image.
Lighting and colours are varied through the model's fields (sun colour and direction, headlight,
ground tint, the ball's red, the drone's grey).  After rendering, optional blur, exposure error
and noise.

Used by ``aircatch dataset render`` (YOLO sets), ``aircatch fit camera-model`` and the perception
tests.  Bodies are posed by writing their free joints' ``qpos`` through the world's model and
data; the world has no public setter for a body pose yet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aircatch.config.models import Scenario
from aircatch.errors import WorldError
from aircatch.geometry.occlusion import SphereView
from aircatch.geometry.rotations import euler_to_matrix, matrix_to_quat
from aircatch.messages import CameraIntrinsics
from aircatch.sensors.image_degradation import AugmentSettings, Degradation, apply_degradation, draw_degradation
from aircatch.sensors.scene_truth import DroneView, SceneTruth
from aircatch.world.cameras import CameraRig
from aircatch.world.target_pattern import make_pattern
from aircatch.world.world import World


def look_rotation(forward_W: np.ndarray, roll: float = 0.0) -> np.ndarray:
    """OpenCV camera axes R_WC looking along ``forward_W``, image upright then rolled by ``roll``
    (rad) about the optical axis."""
    f = np.asarray(forward_W, float)
    f = f / np.linalg.norm(f)
    up = np.array([0.0, 0.0, 1.0])
    if abs(f @ up) > 0.999:
        up = np.array([1.0, 0.0, 0.0])
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    d = np.cross(f, r)
    c, s = math.cos(roll), math.sin(roll)
    return np.column_stack([c * r + s * d, -s * r + c * d, f])


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation Q with Q a = b (unit vectors)."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -0.999999:
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    V = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + V + V @ V / (1.0 + c)


def aim_camera(K: CameraIntrinsics, p_WC: np.ndarray, p_W: np.ndarray, u: float, v: float,
               roll: float = 0.0) -> np.ndarray:
    """Camera axes R_WC of a camera at ``p_WC`` that sees world point ``p_W`` at pixel (u, v),
    rolled by ``roll`` about the line of sight."""
    R_look = look_rotation(np.asarray(p_W, float) - p_WC, roll)
    ray_C = np.array([(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0])
    # R_WC ray_C must point at p_W, i.e. equal R_look e_z: R_WC = R_look Q with Q ray_C = e_z.
    return R_look @ rotation_between(ray_C, np.array([0.0, 0.0, 1.0]))


@dataclass(frozen=True)
class ViewSettings:
    """Ranges of the random views.

    ``mode`` "around": the camera anywhere around the ball or the drone (``distance_m``,
    ``elevation_deg``, the aimed object at a random place in the image).  "post": the camera near
    its UAV's post (its start at its hold altitude, moved by up to ``post_jitter_m``), heading at
    the target's pattern centre give or take ``post_yaw_deg``, pitched by ``post_pitch_deg``: the
    scene as the scenario lays it out for that UAV (the decoys scene's observer).
    """

    mode: str = "around"
    post_jitter_m: tuple[float, float, float] = (5.0, 4.0, 2.0)
    post_yaw_deg: float = 25.0
    post_pitch_deg: tuple[float, float] = (-14.0, 8.0)
    distance_m: tuple[float, float] = (2.0, 40.0)
    # Distances are drawn uniformly in log distance, so every apparent size is well covered.
    log_uniform: bool = True
    # Elevation of the camera seen from the aimed object (deg) and the lowest camera altitude (m).
    elevation_deg: tuple[float, float] = (-30.0, 35.0)
    min_camera_altitude_m: float = 0.8
    max_camera_altitude_m: float = 30.0
    # Where the aimed object lands: pixel coordinates drawn over the image widened by this
    # fraction of its size on each side (so some objects are cut by the border or outside).
    image_margin: float = 0.08
    # Share of views whose aimed object is placed in the central half of the image (each axis)
    # instead: a camera that steers the object to its centre (the end effector's terminal phase)
    # sees it whole at sizes a uniform placement seldom leaves inside the image.
    centre_share: float = 0.0
    # Share of views aimed at the drone rather than the ball.
    aim_drone_share: float = 0.3
    camera_roll_deg: float = 20.0
    target_tilt_deg: float = 10.0
    rod_swing_deg: float = 25.0
    # Lighting (multipliers of the scene's own values) and colours.
    vary_lighting: bool = True
    sun_gain: tuple[float, float] = (0.45, 1.25)
    headlight_gain: tuple[float, float] = (0.5, 1.3)
    ground_tint: float = 0.25
    ball_red: tuple[float, float] = (0.7, 0.95)


@dataclass(frozen=True)
class SyntheticView:
    """One rendered frame with its ground truth.

    ``ball`` and ``drone`` are None when the object is behind the camera (or, for the drone,
    wholly outside the image); ``decoys`` lists the decoy balls in front of the camera.
    """

    image: np.ndarray
    camera: str
    intrinsics: CameraIntrinsics
    R_WC: np.ndarray
    p_WC: np.ndarray
    ball: SphereView | None
    drone: DroneView | None
    decoys: tuple[tuple[str, SphereView], ...]


class SyntheticViews:
    """Poses a scenario's world for random (or given) views and renders one camera.

    Parameters
    ----------
    scenario : the world to render (its target drone, ball, static objects and UAVs).
    camera : name of the UAV camera to render; the first camera of the scenario by default.
    """

    def __init__(self, scenario: Scenario, camera: str | None = None) -> None:
        self.scenario = scenario
        # The world's own randomness (wind) plays no part in a posed view.
        self.world = World(scenario, np.random.default_rng(0))
        self.rig = CameraRig(self.world)
        if not self.rig.names:
            raise WorldError(f"scenario {scenario.name!r} has no UAV camera to render")
        if camera is not None and camera not in self.rig.names:
            raise WorldError(f"scenario {scenario.name!r} has no UAV camera named {camera!r}; "
                             f"have {', '.join(self.rig.names)}")
        self.camera = camera or self.rig.names[0]
        self.K = self.rig.intrinsics(self.camera)
        self.truth = SceneTruth(self.world, self.rig)
        self.owner = self.truth.camera_owner(self.camera)
        # The camera's fixed mount on its UAV: R_BC and p_BC, read off the posed model.
        p_B, R_WB = self.world.pose(self.owner)
        R_WC, p_WC = self.rig.pose(self.camera)
        self._R_BC = R_WB.T @ R_WC
        self._p_BC = R_WB.T @ (p_WC - p_B)
        self._pattern = make_pattern(scenario.target.pattern)
        self._own_mask: np.ndarray | None = None
        m = self.world.model
        self._base = {
            "sun_diffuse": np.array(m.light_diffuse, copy=True),
            "sun_dir": np.array(m.light_dir, copy=True),
            "head_ambient": np.array(m.vis.headlight.ambient, copy=True),
            "head_diffuse": np.array(m.vis.headlight.diffuse, copy=True),
            "ground": np.array(m.mat("ground").rgba, copy=True),
            "ball": np.array(m.geom("ball").rgba, copy=True),
            "target": np.array(m.geom(f"{self.world.target_name}_body").rgba, copy=True),
        }

    def close(self) -> None:
        self.rig.close()

    # ------------------------------------------------------------------------------- posing
    def _set_free(self, name: str, p_W: np.ndarray, R_WB: np.ndarray) -> None:
        m, d = self.world.model, self.world.data
        qa = int(m.joint(f"{name}_free").qposadr[0])
        va = int(m.joint(f"{name}_free").dofadr[0])
        d.qpos[qa:qa + 3] = p_W
        d.qpos[qa + 3:qa + 7] = matrix_to_quat(R_WB)
        d.qvel[va:va + 6] = 0.0

    def pose_target(self, p_W: np.ndarray, R_WB: np.ndarray, swing_x: float = 0.0,
                    swing_y: float = 0.0) -> None:
        """Place the target drone and swing its rod (rad); the ball follows at the rod's end."""
        self._set_free(self.world.target_name, np.asarray(p_W, float), R_WB)
        self.world.set_rod_swing(swing_x, swing_y)

    def pose_camera(self, R_WC: np.ndarray, p_WC: np.ndarray) -> None:
        """Place the camera's UAV so that the camera has pose (R_WC, p_WC)."""
        R_WB = R_WC @ self._R_BC.T
        self._set_free(self.owner, p_WC - R_WB @ self._p_BC, R_WB)

    def set_lighting(self, sun_gain: float = 1.0, sun_dir: np.ndarray | None = None,
                     headlight_gain: float = 1.0, ground_rgb: np.ndarray | None = None,
                     ball_rgb: np.ndarray | None = None, target_grey: float | None = None) -> None:
        """Light and colours relative to the scene's own (gains multiply its values)."""
        m, b = self.world.model, self._base
        m.light_diffuse[:] = np.clip(b["sun_diffuse"] * sun_gain, 0, 1)
        m.light_dir[:] = b["sun_dir"] if sun_dir is None else np.asarray(sun_dir) / np.linalg.norm(sun_dir)
        m.vis.headlight.ambient[:] = np.clip(b["head_ambient"] * headlight_gain, 0, 1)
        m.vis.headlight.diffuse[:] = np.clip(b["head_diffuse"] * headlight_gain, 0, 1)
        m.mat("ground").rgba[:3] = b["ground"][:3] if ground_rgb is None else ground_rgb
        m.geom("ball").rgba[:3] = b["ball"][:3] if ball_rgb is None else ball_rgb
        g = m.geom(f"{self.world.target_name}_body")
        g.rgba[:3] = b["target"][:3] if target_grey is None else target_grey

    # ------------------------------------------------------------------------------ sampling
    def randomize(self, rng: np.random.Generator, s: ViewSettings = ViewSettings()) -> None:
        """Draw a random scene and camera pose (see :class:`ViewSettings`)."""
        if s.vary_lighting:
            az, el = rng.uniform(0, 2 * np.pi), rng.uniform(np.radians(25), np.radians(85))
            self.set_lighting(
                sun_gain=rng.uniform(*s.sun_gain) * (1 + rng.uniform(-0.08, 0.08, 3)),
                sun_dir=-np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]),
                headlight_gain=rng.uniform(*s.headlight_gain),
                ground_rgb=np.clip(1.0 + rng.uniform(-s.ground_tint, s.ground_tint, 3), 0, 1),
                ball_rgb=np.array([rng.uniform(*s.ball_red), rng.uniform(0.0, 0.08), rng.uniform(0.0, 0.08)]),
                target_grey=rng.uniform(0.25, 0.75))
        p_T, _ = self._pattern.reference(rng.uniform(0.0, 120.0))
        tilt = np.radians(s.target_tilt_deg)
        R_T = euler_to_matrix(rng.uniform(-tilt, tilt), rng.uniform(-tilt, tilt), rng.uniform(-np.pi, np.pi))
        sw = np.radians(s.rod_swing_deg)
        self.pose_target(p_T, R_T, rng.uniform(-sw, sw), rng.uniform(-sw, sw))
        if s.mode == "post":
            self._pose_at_post(rng, s)
            return
        if s.mode != "around":
            raise ValueError(f"view mode must be 'around' or 'post', got {s.mode!r}")
        aim = (self.world.pose(self.world.target_name)[0] if rng.uniform() < s.aim_drone_share
               else self.world.ball_position())
        lo, hi = s.distance_m
        dist = float(np.exp(rng.uniform(np.log(lo), np.log(hi))) if s.log_uniform else rng.uniform(lo, hi))
        for _ in range(50):
            az = rng.uniform(0, 2 * np.pi)
            el = np.radians(rng.uniform(*s.elevation_deg))
            p_C = aim + dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
            if s.min_camera_altitude_m <= p_C[2] <= s.max_camera_altitude_m:
                break
        else:
            p_C[2] = np.clip(p_C[2], s.min_camera_altitude_m, s.max_camera_altitude_m)
        W, H = self.K.width, self.K.height
        if s.centre_share > 0 and rng.uniform() < s.centre_share:
            u, v = rng.uniform(0.25 * W, 0.75 * W), rng.uniform(0.25 * H, 0.75 * H)
        else:
            u = rng.uniform(-s.image_margin * W, (1 + s.image_margin) * W)
            v = rng.uniform(-s.image_margin * H, (1 + s.image_margin) * H)
        roll = np.radians(rng.uniform(-s.camera_roll_deg, s.camera_roll_deg))
        self.pose_camera(aim_camera(self.K, p_C, aim, u, v, roll), p_C)

    def _pose_at_post(self, rng: np.random.Generator, s: ViewSettings) -> None:
        u = next(u for u in self.scenario.uavs if u.name == self.owner)
        post = np.array(u.start_m, float) + np.array([0.0, 0.0, u.hold_altitude_m])
        p_C = post + rng.uniform(-1.0, 1.0, 3) * np.array(s.post_jitter_m)
        p_C[2] = np.clip(p_C[2], s.min_camera_altitude_m, s.max_camera_altitude_m)
        to = np.array(self.scenario.target.pattern.center_m, float) - p_C
        yaw = math.atan2(to[1], to[0]) + math.radians(rng.uniform(-s.post_yaw_deg, s.post_yaw_deg))
        pitch = math.radians(rng.uniform(*s.post_pitch_deg))
        roll = math.radians(rng.uniform(-5.0, 5.0))
        # Optical axis along the heading, pitched up by ``pitch``, image rolled by ``roll``.
        f = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)])
        self.pose_camera(look_rotation(f, roll), p_C)

    def render(self, rng: np.random.Generator | None = None,
               augment: AugmentSettings | Degradation | None = None) -> SyntheticView:
        """Render the camera at the current pose, with its ground truth; ``augment`` (with
        ``rng``) degrades the image after rendering: settings are drawn for this frame, a
        :class:`Degradation` already drawn is applied as it is (with fresh noise)."""
        hidden = self.own_uav_mask()
        frame = self.rig.render(self.camera)
        pose = (frame.R_WC, frame.p_W)
        occ = self.truth.occluders(self.camera)
        image = frame.image
        if augment is not None:
            if rng is None:
                raise ValueError("augment needs an rng")
            if isinstance(augment, AugmentSettings):
                augment = draw_degradation(rng, augment)
            image = apply_degradation(image, rng, augment)
        return SyntheticView(
            image=image, camera=self.camera, intrinsics=self.K, R_WC=frame.R_WC, p_WC=frame.p_W,
            ball=self.truth.ball_view(self.camera, occ, pose, hidden),
            drone=self.truth.drone_view(self.camera, pose),
            decoys=tuple(self.truth.decoy_views(self.camera, occ, pose, hidden)))

    def own_uav_mask(self) -> np.ndarray:
        """(H, W) bool: pixels where the camera's own UAV is in view (a grabber's claws and
        basket below its body camera), found once by rendering with and without its geoms.  The
        parts are rigid with the camera as long as the arm does not move, which posing does not
        do."""
        if self._own_mask is None:
            m = self.world.model
            own = m.body(self.owner).id
            geoms = np.nonzero(m.body_rootid[m.geom_bodyid] == own)[0]
            rgba = np.array(m.geom_rgba[geoms], copy=True)
            with_own = self.rig.render(self.camera).image
            m.geom_rgba[geoms, 3] = 0.0  # alpha 0: not drawn
            without = self.rig.render(self.camera).image
            m.geom_rgba[geoms] = rgba
            self._own_mask = np.any(with_own != without, axis=2)
        return self._own_mask

    def sample(self, rng: np.random.Generator, settings: ViewSettings = ViewSettings(),
               augment: AugmentSettings | None = None) -> SyntheticView:
        """A random view, rendered."""
        self.randomize(rng, settings)
        return self.render(rng, augment)

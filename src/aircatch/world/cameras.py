"""The UAVs' cameras in the simulated world: intrinsics, pose, exact projection and rendering by
MuJoCo's own renderer (headless EGL; Mesa renders on the CPU where there is no GPU)."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from aircatch.errors import WorldError
from aircatch.geometry.orbit_camera import OrbitView, orbit_pose
from aircatch.geometry.pinhole import intrinsics_from_fovy, project
from aircatch.messages import CameraFrame, CameraIntrinsics
from aircatch.world.mjcf import CHASE_CAMERA
from aircatch.world.world import World

# MuJoCo cameras look along -z with y up; OpenCV's axes are those turned by pi about x.
_MJ_TO_CV = np.diag([1.0, -1.0, -1.0])
# Added to a geom's bounding radius before it is culled (m): the scene holds float32 positions.
_CULL_MARGIN_M = 0.01
# Near clipping plane (m).  The nearest thing a UAV camera must see is the ball going through the
# ring 0.12 m in front of the end-effector camera, its near side then 3 cm from the lens; with a
# 24-bit depth buffer, depth still resolves to z^2 / (2^24 z_near), about 1 cm, at 60 m, the
# tracker's farthest view.
NEAR_PLANE_M = 0.02
# The name a frame of an orbiting spectator view (render_orbit) carries.
ORBIT_VIEW = "orbit"


class CameraRig:
    """All cameras of a world, plus the spectator views of the videos: the fixed chase view and
    views orbiting a point (:meth:`render_orbit`), both on the world's truth.

    Renderers are created on first use, one per image size, and shared by the cameras of
    that size: an OpenGL context costs far more than a frame.
    """

    def __init__(self, world: World) -> None:
        self.world = world
        sc = world.scenario
        self._intr: dict[str, CameraIntrinsics] = {}
        for u in sc.uavs:
            for c in u.cameras:
                self._intr[c.name] = intrinsics_from_fovy(c.width, c.height, c.fovy_deg)
        self._intr[CHASE_CAMERA] = intrinsics_from_fovy(sc.render.chase_width, sc.render.chase_height,
                                                        sc.render.chase_fovy_deg)
        self._ids = {n: self._cam_id(n) for n in self._intr}
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self._scene_option = mujoco.MjvOption()
        # MuJoCo's visual/map znear is a fraction of the model's extent, not metres (MJCF
        # reference): the scene's 0.01 put the near plane 0.23 m out in the paper's worlds, which
        # cut the ball out of the end-effector camera's view inside about 0.32 m.
        m = world.model
        m.vis.map.znear = NEAR_PLANE_M / m.stat.extent
        # A geom out of view can still cast a shadow or show in a reflection into it.
        self._cull_out_of_view = not (sc.render.shadows or sc.render.reflections)

    def _cam_id(self, name: str) -> int:
        i = mujoco.mj_name2id(self.world.model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if i < 0:
            raise WorldError(f"the world has no camera named {name!r}")
        return int(i)

    @property
    def names(self) -> tuple[str, ...]:
        """UAV cameras (the chase view is not one of them)."""
        return tuple(n for n in self._intr if n != CHASE_CAMERA)

    def intrinsics(self, name: str) -> CameraIntrinsics:
        try:
            return self._intr[name]
        except KeyError:
            raise WorldError(f"no camera named {name!r}; have {sorted(self._intr)}") from None

    def pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(R_WC (3, 3) with OpenCV camera axes, p_W (3,)) of a camera now.  For MuJoCo's
        ``targetbody`` chase camera the pose is only known after a render."""
        i = self._ids[name] if name in self._ids else self._cam_id(name)
        d = self.world.data
        if name != CHASE_CAMERA:
            # cam_xpos/cam_xmat are from the last kinematics pass; recompute them so the pose
            # is that of the current state, not of one physics step ago.
            mujoco.mj_kinematics(self.world.model, d)
            mujoco.mj_camlight(self.world.model, d)
        return d.cam_xmat[i].reshape(3, 3) @ _MJ_TO_CV, d.cam_xpos[i].copy()

    def project(self, name: str, p_W: np.ndarray) -> np.ndarray:
        """Exact (u, v, depth) of world point(s) in camera ``name`` (see geometry.pinhole)."""
        R, p = self.pose(name)
        return project(self.intrinsics(name), R, p, p_W)

    def _renderer(self, K: CameraIntrinsics) -> mujoco.Renderer:
        key = (K.height, K.width)
        r = self._renderers.get(key)
        if r is None:
            r = self._renderers[key] = mujoco.Renderer(self.world.model, K.height, K.width)
        return r

    def render(self, name: str) -> CameraFrame:
        """Render camera ``name`` at the world's current state."""
        K = self.intrinsics(name)
        r = self._renderer(K)
        R, p = self.pose(name)
        r.update_scene(self.world.data, camera=self._ids[name], scene_option=self._scene_option)
        if self._cull_out_of_view and name != CHASE_CAMERA:
            self._cull(r.scene, K, R, p)
        image = r.render()
        if name == CHASE_CAMERA:
            R, p = self.pose(name)
        return CameraFrame(t=self.world.t, camera=name, image=image, intrinsics=K, R_WC=R, p_W=p)

    def render_orbit(self, view: OrbitView) -> CameraFrame:
        """Render a spectator view orbiting a point (MuJoCo's free camera, which takes its field of
        view from the model's visual/global, set to the chase view's) at the chase view's size."""
        K = self.intrinsics(CHASE_CAMERA)
        r = self._renderer(K)
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = view.lookat_W
        cam.distance = view.distance_m
        cam.azimuth = math.degrees(view.azimuth_rad)
        cam.elevation = math.degrees(view.elevation_rad)
        R, p = orbit_pose(view)
        r.update_scene(self.world.data, camera=cam, scene_option=self._scene_option)
        if self._cull_out_of_view:
            self._cull(r.scene, K, R, p)
        return CameraFrame(t=self.world.t, camera=ORBIT_VIEW, image=r.render(), intrinsics=K, R_WC=R, p_W=p)

    def _cull(self, scene: mujoco.MjvScene, K: CameraIntrinsics, R_WC: np.ndarray, p_W: np.ndarray) -> None:
        """Blank the scene's model geoms that lie wholly outside the view frustum.

        A CPU renderer transforms and clips every vertex of every geom, seen or not, and most of
        a UAV camera's scene (its own legs and rotors, vehicles behind it) is out of view.  A geom
        of type mjGEOM_NONE draws nothing; one outside the frustum gives no pixel either (with
        shadows and reflections off), so the image is the same.
        """
        m = self.world.model
        # Camera-frame centres (OpenCV axes, z forward) of every model geom, one matmul.
        c = (self.world.data.geom_xpos - p_W) @ R_WC
        # Side planes through the optical centre: |x| = z tan_x, |y| = z tan_y.
        tan_x, tan_y = 0.5 * K.width / K.fx, 0.5 * K.height / K.fy
        rb = m.geom_rbound + _CULL_MARGIN_M
        outside = ((c[:, 2] < -rb)
                   | ((np.abs(c[:, 0]) - tan_x * c[:, 2]) > rb * math.sqrt(1.0 + tan_x * tan_x))
                   | ((np.abs(c[:, 1]) - tan_y * c[:, 2]) > rb * math.sqrt(1.0 + tan_y * tan_y)))
        # Planes are infinite for rendering too (their rbound is 0).
        outside &= m.geom_type != mujoco.mjtGeom.mjGEOM_PLANE
        if not outside.any():
            return
        geom = mujoco.mjtObj.mjOBJ_GEOM
        none = mujoco.mjtGeom.mjGEOM_NONE
        for i in range(scene.ngeom):
            g = scene.geoms[i]
            if g.objtype == geom and outside[g.objid]:
                g.type = none

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    def sees(self, name: str, p_W: np.ndarray, margin_px: float = 0.0) -> bool:
        """Is world point p_W in front of camera ``name`` and inside its image?"""
        u, v, z = self.project(name, p_W)
        K = self.intrinsics(name)
        return bool(z > 0 and -margin_px <= u <= K.width - 1 + margin_px
                    and -margin_px <= v <= K.height - 1 + margin_px and math.isfinite(u))

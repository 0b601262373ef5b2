"""Builds the MuJoCo model (MJCF XML) of a scenario.

Naming is the contract with :mod:`aircatch.world.world`: a UAV ``u`` is body ``u`` with rotor
sites and actuators ``u_rotor{i}``/``u_motor{i}``; a grabber's arm is body ``u_arm`` on slide
joint ``u_arm_slide`` driven by actuator ``u_arm_drive``, its end effector body ``u_ee`` with the
switch site ``u_switch``; the target is body ``<target>`` with rod ``<target>_rod`` and the free
body ``ball``, held by the equality constraint ``ball_attach``.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

from aircatch.config.models import (AirframeConfig, CameraMount, ManipulatorConfig, ObjectKind,
                                    Scenario, UavConfig)
from aircatch.config.airframe_geometry import gear_height
from aircatch.control.mass_properties import ARM_OWN_INERTIA, frame_com
from aircatch.control.multirotor import max_rotor_thrust, rotor_layout
from aircatch.geometry.rotations import camera_rotation, euler_to_matrix, matrix_to_quat

BALL = "ball"
BALL_ATTACH = "ball_attach"
CHASE_CAMERA = "chase"
# Geom group of the rack, which runs under the body and must not blind the downward lidar.
RACK_GROUP = 3


@dataclass
class Layout:
    """Geometry the world needs to interpret the model: landing-gear heights, basket sizes."""

    gear_height: dict[str, float] = field(default_factory=dict)
    camera_owner: dict[str, str] = field(default_factory=dict)


def _fmt(v) -> str:
    if isinstance(v, (list, tuple, np.ndarray)):
        return " ".join(f"{float(x):.6g}" for x in v)
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _el(parent: ET.Element, tag: str, **attrs) -> ET.Element:
    return ET.SubElement(parent, tag, {k.rstrip("_"): _fmt(v) for k, v in attrs.items() if v is not None})


def mujoco_camera_quat(R_MC: np.ndarray) -> np.ndarray:
    """Quaternion of a MuJoCo camera whose OpenCV axes in its parent frame are R_MC.  MuJoCo
    cameras look along their -z with y up, i.e. OpenCV's axes turned by pi about x."""
    return matrix_to_quat(R_MC @ np.diag([1.0, -1.0, -1.0]))


def _airframe(body: ET.Element, name: str, af: AirframeConfig, mass: float, leg: float,
              props_collide: bool, com=(0.0, 0.0, 0.0)) -> None:
    sx, sy, sz = (x / 2 for x in af.body_size_m)
    _el(body, "inertial", pos=com, mass=mass, diaginertia=af.inertia_kgm2)
    _el(body, "geom", name=f"{name}_body", type_="box", size=(sx, sy, sz), rgba=af.color_rgba,
        mass=0)
    pos, _ = rotor_layout(af)
    for i, p in enumerate(pos):
        _el(body, "geom", name=f"{name}_arm{i}", type_="capsule", fromto=(0, 0, 0, p[0], p[1], 0),
            size=0.012, rgba=af.color_rgba, mass=0, contype=0, conaffinity=0)
        _el(body, "geom", name=f"{name}_prop{i}", type_="cylinder", pos=(p[0], p[1], sz + 0.01),
            size=(af.prop_radius_m, 0.004), rgba=(0.1, 0.1, 0.1, 0.35), mass=0,
            contype=1 if props_collide else 0, conaffinity=1 if props_collide else 0)
        _el(body, "site", name=f"{name}_rotor{i}", pos=(p[0], p[1], sz), size=0.01)
    for i, (x, y) in enumerate([(1, 1), (-1, 1), (-1, -1), (1, -1)]):
        _el(body, "geom", name=f"{name}_leg{i}", type_="capsule",
            fromto=(0.7 * sx * x, 0.7 * sy * y, -sz, 0.9 * sx * x, 0.9 * sy * y, -leg + 0.01),
            size=0.01, rgba=(0.15, 0.15, 0.15, 1), mass=0, friction=(1.0, 0.01, 0.001))


def _manipulator(body: ET.Element, name: str, m: ManipulatorConfig) -> ET.Element:
    arm = _el(body, "body", name=f"{name}_arm", pos=m.mount_m)
    _el(arm, "inertial", pos=(m.retracted_length_m, 0, 0), mass=m.mass_kg,
        diaginertia=ARM_OWN_INERTIA)
    _el(arm, "joint", name=f"{name}_arm_slide", type_="slide", axis=(1, 0, 0),
        range_=(-0.01, m.stroke_m), limited="true", damping=8.0, armature=0.05)
    _el(arm, "geom", name=f"{name}_rack", type_="capsule",
        fromto=(-m.stroke_m, 0, 0, m.retracted_length_m, 0, 0), size=0.012,
        rgba=(0.1, 0.1, 0.1, 1), mass=0, contype=0, conaffinity=0, group=RACK_GROUP)
    tilt = math.radians(m.basket_tilt_deg)
    ee = _el(arm, "body", name=f"{name}_ee", pos=(m.retracted_length_m, 0, 0),
             quat=matrix_to_quat(euler_to_matrix(0.0, -tilt, 0.0)))
    R = m.ring_inner_radius_m + m.ring_tube_radius_m
    rgba_ring = (0.9, 0.75, 0.1, 1)
    # The ring and the basket are open along the top, a slot narrower than the ball through
    # which the rod slides as the ball goes in: the rod never snags on the ring's rim, and the
    # base pushes the ball off the rod deep inside the basket.
    slot = math.radians(m.slot_half_angle_deg)
    arc0, arc = math.pi / 2 + slot, 2 * math.pi - 2 * slot
    n_ring = 12
    for i in range(n_ring):
        a0, a1 = arc0 + arc * i / n_ring, arc0 + arc * (i + 1) / n_ring
        _el(ee, "geom", name=f"{name}_ring{i}", type_="capsule",
            fromto=(0, R * math.cos(a0), R * math.sin(a0), 0, R * math.cos(a1), R * math.sin(a1)),
            size=m.ring_tube_radius_m, rgba=rgba_ring, mass=0)
    for j in range(m.claw_count):
        # The first and last claws stand at the slot's edges, where the rod passes.
        a = arc0 + arc * j / (m.claw_count - 1)
        # Claws flare outwards by about 15 degrees: a funnel that guides the ball into the ring.
        r1 = R + m.claw_length_m * 0.27
        _el(ee, "geom", name=f"{name}_claw{j}", type_="capsule",
            fromto=(0, R * math.cos(a), R * math.sin(a), m.claw_length_m, r1 * math.cos(a), r1 * math.sin(a)),
            size=0.006, rgba=rgba_ring, mass=0)
    n_wall = 8
    half_chord = R * math.tan(math.pi / n_wall) + 0.004
    for k in range(n_wall):
        a = 2 * math.pi * k / n_wall
        if abs(math.remainder(a - math.pi / 2, 2 * math.pi)) < slot:
            continue
        Rk = euler_to_matrix(a, 0.0, 0.0)
        _el(ee, "geom", name=f"{name}_wall{k}", type_="box",
            pos=(-m.basket_depth_m / 2, (R + 0.008) * math.cos(a), (R + 0.008) * math.sin(a)),
            quat=matrix_to_quat(Rk), size=(m.basket_depth_m / 2, 0.006, half_chord),
            rgba=(0.85, 0.85, 0.9, 0.5), mass=0)
    _el(ee, "geom", name=f"{name}_base", type_="cylinder", pos=(-m.basket_depth_m, 0, 0),
        quat=matrix_to_quat(euler_to_matrix(0.0, math.pi / 2, 0.0)), size=(R + 0.01, 0.008),
        rgba=(0.3, 0.3, 0.35, 1), mass=0)
    _el(ee, "site", name=f"{name}_switch", pos=(-m.basket_depth_m + 0.008, 0, 0), size=0.01)
    return ee


def _uav(world: ET.Element, actuators: ET.Element, contacts: ET.Element, u: UavConfig,
         layout: Layout) -> None:
    h = gear_height(u)
    layout.gear_height[u.name] = h
    x, y, z = u.start_m
    body = _el(world, "body", name=u.name, pos=(x, y, z + h),
               quat=matrix_to_quat(euler_to_matrix(0, 0, math.radians(u.start_yaw_deg))))
    _el(body, "freejoint", name=f"{u.name}_free")
    frame_mass = u.airframe.mass_kg - (u.manipulator.mass_kg if u.manipulator else 0.0)
    _airframe(body, u.name, u.airframe, frame_mass, h, props_collide=True, com=frame_com(u))
    ee = None
    if u.manipulator is not None:
        ee = _manipulator(body, u.name, u.manipulator)
        # The basket sits under the front rotors; it is rigid with the frame, not in contact.
        _el(contacts, "exclude", body1=u.name, body2=f"{u.name}_ee")
        m = u.manipulator
        _el(actuators, "position", name=f"{u.name}_arm_drive", joint=f"{u.name}_arm_slide",
            kp=400.0, ctrlrange=(0, m.stroke_m), ctrllimited="true", forcerange=(-60, 60),
            forcelimited="true")
    for cam in u.cameras:
        parent = body if cam.mount == CameraMount.BODY else ee
        pos = cam.position_m
        if cam.mount == CameraMount.END_EFFECTOR:
            # Inside the basket, just in front of the base, looking out through the ring.
            pos = (-u.manipulator.basket_depth_m + 0.03 + pos[0], pos[1], pos[2])
        _el(parent, "camera", name=cam.name, pos=pos,
            quat=mujoco_camera_quat(camera_rotation(cam.pitch_up_deg)), fovy=cam.fovy_deg)
        layout.camera_owner[cam.name] = u.name
    _, spin = rotor_layout(u.airframe)
    t_max = max_rotor_thrust(u.airframe)
    for i in range(4):
        _el(actuators, "general", name=f"{u.name}_motor{i}", site=f"{u.name}_rotor{i}",
            gear=(0, 0, 1, 0, 0, -spin[i] * u.airframe.moment_constant_m), dyntype="filter",
            dynprm=u.airframe.motor_time_constant_s, ctrlrange=(0, t_max), ctrllimited="true")


def _target(world: ET.Element, actuators: ET.Element, contacts: ET.Element, sc: Scenario) -> None:
    tg = sc.target
    from aircatch.world.target_pattern import make_pattern  # local: pattern module imports config only

    p0, _ = make_pattern(tg.pattern).reference(0.0)
    body = _el(world, "body", name=tg.name, pos=p0,
               quat=matrix_to_quat(euler_to_matrix(0, 0, make_pattern(tg.pattern).heading)))
    _el(body, "freejoint", name=f"{tg.name}_free")
    _airframe(body, tg.name, tg.airframe, tg.airframe.mass_kg, 0.05, props_collide=True)
    rod = tg.rod
    sz = tg.airframe.body_size_m[2] / 2
    rb = _el(body, "body", name=f"{tg.name}_rod", pos=(0, 0, -sz))
    _el(rb, "joint", name=f"{tg.name}_rod_x", type_="hinge", axis=(1, 0, 0), damping=rod.joint_damping)
    _el(rb, "joint", name=f"{tg.name}_rod_y", type_="hinge", axis=(0, 1, 0), damping=rod.joint_damping)
    _el(rb, "geom", name=f"{tg.name}_rod", type_="capsule", fromto=(0, 0, 0, 0, 0, -rod.rod_length_m),
        size=rod.rod_radius_m, mass=rod.rod_mass_kg, rgba=(0.15, 0.15, 0.15, 1))
    r = rod.ball_diameter_m / 2
    ball = _el(world, "body", name=BALL, pos=(p0[0], p0[1], p0[2] - sz - rod.rod_length_m - r))
    _el(ball, "freejoint", name=f"{BALL}_free")
    _el(ball, "geom", name=BALL, type_="sphere", size=r, mass=rod.ball_mass_kg, rgba=rod.ball_rgba,
        friction=(0.8, 0.01, 0.001), solref=(0.01, 1.0))
    _el(contacts, "exclude", body1=f"{tg.name}_rod", body2=BALL)
    _el(contacts, "exclude", body1=tg.name, body2=BALL)
    _, spin = rotor_layout(tg.airframe)
    t_max = max_rotor_thrust(tg.airframe)
    for i in range(4):
        _el(actuators, "general", name=f"{tg.name}_motor{i}", site=f"{tg.name}_rotor{i}",
            gear=(0, 0, 1, 0, 0, -spin[i] * tg.airframe.moment_constant_m), dyntype="filter",
            dynprm=tg.airframe.motor_time_constant_s, ctrlrange=(0, t_max), ctrllimited="true")


def _objects(world: ET.Element, sc: Scenario) -> None:
    for o in sc.objects:
        x, y, z = o.position_m
        q = matrix_to_quat(euler_to_matrix(0, 0, math.radians(o.yaw_deg)))
        if o.kind == ObjectKind.DECOY_BALL:
            radius, pole = o.size_m[0], o.size_m[1]
            _el(world, "geom", name=f"{o.name}_pole", type_="cylinder", pos=(x, y, pole / 2),
                size=(0.03, pole / 2), rgba=(0.5, 0.5, 0.5, 1))
            _el(world, "geom", name=o.name, type_="sphere", pos=(x, y, pole + radius), size=radius,
                rgba=o.rgba)
            continue
        if o.kind == ObjectKind.ROOF and z - o.size_m[2] > 0.01:
            # The building under the roof, so the roof does not float.
            hb = (z - o.size_m[2]) / 2
            _el(world, "geom", name=f"{o.name}_building", type_="box", pos=(x, y, hb), quat=q,
                size=(o.size_m[0] * 0.95, o.size_m[1] * 0.95, hb), rgba=(0.75, 0.72, 0.65, 1))
        _el(world, "geom", name=o.name, type_="box", pos=(x, y, z), quat=q, size=o.size_m, rgba=o.rgba)


def look_at_rotation(eye, target) -> np.ndarray:
    """OpenCV camera axes (columns: right, down, forward) of a camera at ``eye`` looking at
    ``target``, image upright (world z up)."""
    f = np.asarray(target, float) - np.asarray(eye, float)
    f /= np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    return np.column_stack([r, np.cross(f, r), f])


def chase_view(sc: Scenario) -> tuple[tuple[float, float, float], np.ndarray]:
    """Where the chase camera stands and what it looks at: the middle of the UAVs' starts and
    the target's pattern, from the south, far enough back for all of them to fit in view (or
    from the configured spot)."""
    pts = np.array([u.start_m for u in sc.uavs] + [sc.target.pattern.center_m])
    mid = pts.mean(axis=0)
    mid[2] = 0.5 * float(pts[:, 2].max())
    if sc.render.chase_position_m is not None:
        return sc.render.chase_position_m, mid
    spread = float(max(np.ptp(pts[:, 0]), np.ptp(pts[:, 1])) + 6.0)
    back = 0.5 * spread / math.tan(math.radians(sc.render.chase_fovy_deg) / 2) * 1.3 + 3.0
    return (float(mid[0]), float(mid[1] - back), float(pts[:, 2].max()) + 3.0), mid


def build_mjcf(sc: Scenario) -> tuple[str, Layout]:
    """MJCF text of the scenario's world and the layout facts the world needs."""
    layout = Layout()
    root = ET.Element("mujoco", model=sc.name)
    _el(root, "compiler", angle="radian", autolimits="true")
    # MuJoCo's Euler treats joint damping implicitly and contacts are solved implicitly anyway;
    # implicitfast would only add velocity derivatives of forces this model does not have.
    _el(root, "option", timestep=1.0 / sc.sim.physics_rate_hz, integrator="Euler",
        density=0.0, viscosity=0.0,)
    vis = _el(root, "visual")
    w = max([sc.render.chase_width] + [c.width for u in sc.uavs for c in u.cameras])
    h = max([sc.render.chase_height] + [c.height for u in sc.uavs for c in u.cameras])
    # A free camera (the video's follow view) takes its field of view from visual/global, not
    # from a camera element: the chase view's, so both spectator views share one set of intrinsics.
    _el(vis, "global", offwidth=w, offheight=h, fovy=sc.render.chase_fovy_deg)
    _el(vis, "quality", shadowsize=4096 if sc.render.shadows else 0, offsamples=sc.render.multisamples)
    _el(vis, "headlight", ambient=(0.35, 0.35, 0.35), diffuse=(0.45, 0.45, 0.45), specular=(0, 0, 0))
    _el(vis, "map", znear=0.01, zfar=500)
    asset = _el(root, "asset")
    _el(asset, "texture", name="sky", type_="skybox", builtin="gradient", rgb1=(0.55, 0.72, 0.92),
        rgb2=(0.95, 0.97, 1.0), width=256, height=256)
    _el(asset, "texture", name="ground", type_="2d", builtin="checker", rgb1=(0.42, 0.5, 0.33),
        rgb2=(0.38, 0.46, 0.3), width=512, height=512, mark="edge", markrgb=(0.5, 0.55, 0.45))
    _el(asset, "material", name="ground", texture="ground", texrepeat=(sc.arena.size_x / 4, sc.arena.size_y / 4),
        reflectance=0.15 if sc.render.reflections else 0.0)
    wb = _el(root, "worldbody")
    _el(wb, "light", name="sun", directional="true", pos=(0, 0, 50), dir=(0.3, 0.2, -1),
        diffuse=(0.7, 0.7, 0.68), castshadow="true" if sc.render.shadows else "false")
    # A plane's third size only subdivides it for rendering, which refines the per-vertex
    # lighting of point and spot lights; this world's lights are directional and light a flat
    # plane evenly.  Every cell is vertex work for a CPU renderer: 0.1 m cells cost about 40 %
    # of a 640x480 frame under Mesa, and 4 m cells give the same image up to a few pixels of
    # rounding at the horizon.
    _el(wb, "geom", name="ground", type_="plane", size=(sc.arena.size_x, sc.arena.size_y, 4.0),
        material="ground", friction=(1.0, 0.01, 0.001))
    pos, look_at = chase_view(sc)
    _el(wb, "camera", name=CHASE_CAMERA, pos=pos, quat=mujoco_camera_quat(look_at_rotation(pos, look_at)),
        fovy=sc.render.chase_fovy_deg)
    actuators = ET.Element("actuator")
    contacts = ET.Element("contact")
    for u in sc.uavs:
        _uav(wb, actuators, contacts, u, layout)
    _target(wb, actuators, contacts, sc)
    _objects(wb, sc)
    equality = _el(root, "equality")
    r = sc.target.rod.ball_diameter_m / 2
    # Stiff and critically damped: the attachment should transmit forces, not bounce.
    _el(equality, "connect", name=BALL_ATTACH, body1=BALL, body2=f"{sc.target.name}_rod",
        anchor=(0, 0, r), solref=(0.004, 1.0))
    root.append(contacts)
    root.append(actuators)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode"), layout

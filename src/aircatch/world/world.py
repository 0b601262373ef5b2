"""The simulated world: MuJoCo physics of our UAVs, the target drone with its rod and ball, wind,
drag, the ball's release and the events, behind named, meaning-level accessors.

Only this package imports MuJoCo.  One call of :meth:`World.step` advances one control period
(``physics_rate_hz / control_rate_hz`` physics steps); motor and arm commands written between two
calls act over the whole period, as a flight controller's outputs do.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import mujoco
import numpy as np

from aircatch.config.models import Role, Scenario
from aircatch.control.multirotor import ControlTarget, MultirotorController
from aircatch.errors import InvalidStateError, WorldError
from aircatch.messages import Event, EventKind, Part, Touch
from aircatch.world import aero
from aircatch.world.body_states import FreeBodyStates
from aircatch.world.contact_gate import ContactGate
from aircatch.world.mjcf import BALL, BALL_ATTACH, RACK_GROUP, build_mjcf
from aircatch.world.target_pattern import make_pattern
from aircatch.world.wind import WindField

# Owners of geoms, for classifying contacts: the scene, the target drone and its rod, the ball,
# then two per UAV of ours (its airframe, then its manipulator).
_GROUND, _OBJECT, _TARGET, _ROD, _BALL = 0, 1, 2, 3, 4
_FIRST_UAV = 5
# A touching pair of owners (lo, hi) is coded lo * _PAIR_BASE + hi.
_PAIR_BASE = 64
_NO_CONTACT = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)


class BodyState(NamedTuple):
    """Kinematic state of a free body as plain floats (the autopilot's fast path); immutable.
    A named tuple rather than a frozen dataclass: it is built several times per control tick,
    and a frozen dataclass's ``__init__`` costs about three times as much.

    ``p`` world position (m), ``v`` world velocity (m/s), ``R`` R_WB row-major (9,), ``omega``
    body-frame angular rates (rad/s), ``q`` quaternion (w, x, y, z).
    """

    p: tuple[float, float, float]
    v: tuple[float, float, float]
    q: tuple[float, float, float, float]
    R: tuple[float, ...]
    omega: tuple[float, float, float]


class World:
    """MuJoCo world of a scenario.

    Parameters
    ----------
    scenario : the validated scenario.
    rng : the generator for the world's randomness (turbulence, gusts).
    """

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        self.scenario = scenario
        xml, self.layout = build_mjcf(scenario)
        self.xml = xml
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.dt_physics = float(m.opt.timestep)
        self.substeps = int(round(scenario.sim.physics_rate_hz / scenario.sim.control_rate_hz))
        self.dt_control = self.dt_physics * self.substeps
        self._air_every = int(round(scenario.sim.control_rate_hz / scenario.sim.air_rate_hz))
        self._tick = 0
        self._substep = 0
        self._period_slow = False
        self.uav_names = tuple(u.name for u in scenario.uavs)
        self.target_name = scenario.target.name
        self._free = {}
        # Views of each free body's qpos (7) and qvel (6) rows: MjData's arrays never move, and a
        # view's tolist() is several times cheaper than slicing the whole array per read.
        self._qpos_qvel: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for name in self.uav_names + (self.target_name, BALL):
            jid = self._id(mujoco.mjtObj.mjOBJ_JOINT, f"{name}_free")
            qa, va = int(m.jnt_qposadr[jid]), int(m.jnt_dofadr[jid])
            self._free[name] = (qa, va, self._id(mujoco.mjtObj.mjOBJ_BODY, name))
            self._qpos_qvel[name] = (self.data.qpos[qa:qa + 7], self.data.qvel[va:va + 6])
        self._states = FreeBodyStates(self.data.qpos, self.data.qvel,
                                      {n: (qa, va) for n, (qa, va, _) in self._free.items()}, BodyState)
        self._motors = {name: np.array([self._id(mujoco.mjtObj.mjOBJ_ACTUATOR, f"{name}_motor{i}")
                                        for i in range(4)])
                        for name in self.uav_names + (self.target_name,)}
        # The rotor commands as views of ctrl, written once per control tick per vehicle.
        self._rotor_ctrl: dict[str, np.ndarray] = {}
        for name, ids in self._motors.items():
            if not np.array_equal(ids, ids[0] + np.arange(4)):
                raise WorldError(f"the motors of {name} are not consecutive actuators: {ids.tolist()}")
            self._rotor_ctrl[name] = self.data.ctrl[ids[0]:ids[0] + 4]
        self._arm = {}
        for u in scenario.uavs:
            if u.manipulator is not None:
                self._arm[u.name] = dict(
                    act=self._id(mujoco.mjtObj.mjOBJ_ACTUATOR, f"{u.name}_arm_drive"),
                    qadr=int(m.jnt_qposadr[self._id(mujoco.mjtObj.mjOBJ_JOINT, f"{u.name}_arm_slide")]),
                    ee=self._id(mujoco.mjtObj.mjOBJ_BODY, f"{u.name}_ee"),
                    cfg=u.manipulator, target=0.0)
        self._rod_body = self._id(mujoco.mjtObj.mjOBJ_BODY, f"{self.target_name}_rod")
        self._eq_ball = self._id(mujoco.mjtObj.mjOBJ_EQUALITY, BALL_ATTACH)
        if _FIRST_UAV + 2 * len(self.uav_names) > _PAIR_BASE:
            raise WorldError(f"at most {(_PAIR_BASE - _FIRST_UAV) // 2} UAVs, got {len(self.uav_names)}")
        # A list, not an array: the contact checks index it per physics step with a handful of
        # contacts, where numpy's per-call overhead would be most of their cost.
        self._owner: list[int] = self._geom_owners().tolist()
        self._geom_names = [self._geom_name(g) for g in range(m.ngeom)]

        tg = scenario.target
        self._pattern = make_pattern(tg.pattern)
        self._target_ctrl = MultirotorController(tg.airframe, tg.autopilot, self.dt_control)
        # One turbulence stream per airframe; the rod and ball share the target's.
        self._wind = WindField(scenario.wind, len(self.uav_names) + 1, self.dt_control, rng)
        self._air_W = np.tile(self._wind.mean_W, (len(self.uav_names) + 1, 1))
        self._rod_vel = np.zeros(6)
        self._drag = np.zeros((m.nbody, 6))
        # The airframes in the wind field's body order: our UAVs, then the target.
        frames = [*self.uav_names, tg.name]
        rod = tg.rod
        self._air_loads = aero.AirLoads(
            self.data.qpos, self.data.qvel, self.data.xmat, self._drag,
            np.array([self._free[n][0] for n in frames], dtype=np.intc),
            np.array([self._free[n][1] for n in frames], dtype=np.intc),
            np.array([self._free[n][2] for n in frames], dtype=np.intc),
            np.array([u.airframe.drag_coefficient for u in scenario.uavs] + [tg.airframe.drag_coefficient],
                     dtype=float),
            self._free[BALL][1], self._free[BALL][2], aero.sphere_drag_constant(rod.ball_drag_cd, rod.ball_diameter_m),
            self._rod_body, aero.rod_drag_constant(rod.rod_drag_cd, 2 * rod.rod_radius_m, rod.rod_length_m))
        self._air_alt = np.empty(len(frames))
        self._air_bodies = np.array([self._free[n][2] for n in frames], dtype=np.intc)
        self._air_speed = np.empty(len(frames))

        self.events: list[Event] = []
        # Views made once: every attribute read of MjModel/MjData builds a new wrapper.
        self._opt = m.opt
        self._qacc = self.data.qacc
        mujoco.mj_forward(m, self.data)
        self._contact_gate = ContactGate(m, self.data, self.dt_control)
        self._touching: set[int] = set(self._pair_codes(self._contact_geoms()))
        # A UAV touching the ground is an event only once it has flown: standing on the ground
        # at the start, as its feet settle, is not.
        self._airborne = {name: False for name in self.uav_names}
        self._switch_closed = {name: False for name in self._arm}
        self._outside = {name: False for name in self.uav_names}
        self.ball_attached = True
        self._external: dict[int, np.ndarray] = {}
        swing = scenario.target.rod.initial_swing_deg
        if swing != (0.0, 0.0):
            self.set_rod_swing(math.radians(swing[0]), math.radians(swing[1]))

    # ------------------------------------------------------------------ construction helpers
    def _id(self, kind, name: str) -> int:
        i = mujoco.mj_name2id(self.model, kind, name)
        if i < 0:
            raise WorldError(f"the world has no {kind.name[6:].lower()} named {name!r}")
        return int(i)

    def _geom_name(self, g: int) -> str:
        name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, g)
        if name is None:
            raise WorldError(f"geom {g} has no name: contacts with it could not be reported")
        return name

    def _geom_owners(self) -> np.ndarray:
        m = self.model
        body_owner = np.full(m.nbody, _OBJECT, dtype=np.int64)
        uav_index = {n: _FIRST_UAV + 2 * i for i, n in enumerate(self.uav_names)}
        for b in range(m.nbody):
            root, chain = b, [b]
            while m.body_parentid[root] != 0:
                root = int(m.body_parentid[root])
                chain.append(root)
            rname = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, root)
            if rname in uav_index:
                # The arm body and everything on it (the end effector) is the manipulator.
                names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, c) for c in chain}
                body_owner[b] = uav_index[rname] + (f"{rname}_arm" in names)
            elif rname == self.target_name:
                body_owner[b] = _ROD if b == self._rod_body else _TARGET
            elif rname == BALL:
                body_owner[b] = _BALL
        owner = body_owner[m.geom_bodyid].copy()
        owner[self._id(mujoco.mjtObj.mjOBJ_GEOM, "ground")] = _GROUND
        return owner

    # ------------------------------------------------------------------------------ accessors
    @property
    def t(self) -> float:
        return float(self.data.time)

    def body_state(self, name: str) -> BodyState:
        """State of a free body: a UAV, the target drone or the ball."""
        try:
            return self._states.read(name)
        except KeyError:
            raise WorldError(f"no free body named {name!r}; have {sorted(self._free)}") from None

    def pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(p_W (3,), R_WB (3, 3)) of a named free body."""
        s = self.body_state(name)
        return np.array(s.p), np.array(s.R).reshape(3, 3)

    def ball_position(self) -> np.ndarray:
        """Centre of the ball (m, world)."""
        return np.array(self.body_state(BALL).p)

    def rod_pivot(self) -> np.ndarray:
        """Top of the rod, where it hangs from the target drone (m, world)."""
        return self.data.xpos[self._rod_body].copy()

    def rotor_thrusts(self, name: str) -> np.ndarray:
        """Actual (lagged) thrust of each rotor (N)."""
        return self.data.actuator_force[self._motors[name]].copy()

    def set_rotor_thrusts(self, name: str, thrusts) -> None:
        """Command the four rotors of UAV ``name`` (N); held until the next command."""
        if name == self.target_name or name not in self._rotor_ctrl:
            raise WorldError(f"no UAV named {name!r}")
        # A sum is finite only if every term is (one that overflows is no valid command either).
        if not math.isfinite(thrusts[0] + thrusts[1] + thrusts[2] + thrusts[3]):
            raise InvalidStateError(f"rotor thrust command for {name} is not finite: {thrusts}")
        self._rotor_ctrl[name][:] = thrusts

    def has_arm(self, name: str) -> bool:
        return name in self._arm

    def set_arm_extension(self, name: str, extension_m: float) -> None:
        """Target extension of the arm (m, 0 = retracted); the rack moves at its rated speed."""
        arm = self._arm.get(name)
        if arm is None:
            raise WorldError(f"UAV {name!r} has no manipulator")
        if not math.isfinite(extension_m):
            raise InvalidStateError(f"arm extension for {name} is not finite")
        arm["target"] = min(max(extension_m, 0.0), arm["cfg"].stroke_m)

    def arm_extension(self, name: str) -> float:
        return float(self.data.qpos[self._arm[name]["qadr"]])

    def ee_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(p_W, R_WE) of the end effector (ring centre; x along the basket axis, out of it)."""
        b = self._arm[name]["ee"]
        return self.data.xpos[b].copy(), self.data.xmat[b].reshape(3, 3).copy()

    def _ball_in_ee(self, name: str, part: str):
        """(manipulator config, ball centre in the end effector's frame as three floats) for
        UAV ``name``'s basket; ``part`` names what was asked for in the error if it has none."""
        arm = self._arm.get(name)
        if arm is None:
            raise WorldError(f"UAV {name!r} has no {part}")
        d = self.data
        R = d.xmat[arm["ee"]].tolist()
        ex, ey, ez = d.xpos[arm["ee"]].tolist()
        bx, by, bz = self._qpos_qvel[BALL][0][:3].tolist()
        dx, dy, dz = bx - ex, by - ey, bz - ez
        # b = R_WE^T (p_ball - p_ee), in scalars: the switch is read every few control ticks.
        return (arm["cfg"], R[0] * dx + R[3] * dy + R[6] * dz, R[1] * dx + R[4] * dy + R[7] * dz,
                R[2] * dx + R[5] * dy + R[8] * dz)

    def grab_switch(self, name: str) -> bool:
        """The basket's proximity switches: closed when the ball lies in the basket."""
        cfg, b0, b1, b2 = self._ball_in_ee(name, "grab switch")
        r = self.scenario.target.rod.ball_diameter_m / 2
        base = -cfg.basket_depth_m + 0.008
        gap = b0 - r - base
        return -0.01 <= gap <= cfg.switch_gap_m and math.hypot(b1, b2) <= cfg.ring_inner_radius_m

    def ball_in_basket(self, name: str) -> bool:
        """Ground truth: the ball is off its rod and its centre lies inside the basket (behind
        the ring's plane, in front of the base, within the ring).  The switches only see a
        ball that rests against the base; one jolted a few centimetres forward on landing is
        still caught."""
        cfg, b0, b1, b2 = self._ball_in_ee(name, "basket")
        if self.ball_attached:
            return False
        return -cfg.basket_depth_m <= b0 <= 0.0 and math.hypot(b1, b2) <= cfg.ring_inner_radius_m

    def specific_force(self, name: str) -> tuple[float, float, float]:
        """What an accelerometer at the origin of body ``name`` reads (m/s^2, body frame): its
        acceleration over the last physics step less gravity, so (0, 0, g) at rest.  Plain floats:
        ArduPilot in the loop asks for it every physics step."""
        if name not in self._free:
            raise WorldError(f"no free body named {name!r}; have {sorted(self._free)}")
        va = self._free[name][1]
        # A free joint's first three velocities are the body origin's, in the world frame.
        ax, ay, az = self.data.qacc[va:va + 3].tolist()
        gx, gy, gz = self.model.opt.gravity.tolist()
        fx, fy, fz = ax - gx, ay - gy, az - gz
        R = self.body_state(name).R
        return (R[0] * fx + R[3] * fy + R[6] * fz, R[1] * fx + R[4] * fy + R[7] * fz,
                R[2] * fx + R[5] * fy + R[8] * fz)

    def airborne(self, name: str) -> bool:
        """UAV ``name`` has flown clear of the ground since it last touched it."""
        if name not in self._airborne:
            raise WorldError(f"no UAV named {name!r}")
        return self._airborne[name]

    def lidar_range(self, name: str) -> float:
        """Distance (m) along the body's -z axis to the first thing below, inf if none."""
        s = self.body_state(name)
        direction = np.array([-s.R[2], -s.R[5], -s.R[8]])
        geomid = np.zeros(1, dtype=np.int32)
        groups = np.ones(6, dtype=np.uint8)
        groups[RACK_GROUP] = 0
        dist = mujoco.mj_ray(self.model, self.data, np.array(s.p), direction, groups, 1,
                             self._free[name][2], geomid)
        return float(dist) if dist >= 0 else math.inf

    def air_velocity(self, name: str) -> np.ndarray:
        """Wind (mean + turbulence + gust) acting on a UAV or the target group (m/s, world)."""
        i = self.uav_names.index(name) if name in self.uav_names else len(self.uav_names)
        return self._air_W[i].copy()

    @property
    def wind_mean_W(self) -> np.ndarray:
        return self._wind.mean_W

    # ----------------------------------------------------------------------------- stepping
    def step(self) -> None:
        """Advance one control period."""
        slow = self._begin_period()
        m, d = self.model, self.data
        if self._contact_gate.possible():
            # Something may touch within this period: check every physics step, so that a
            # contact that starts and ends inside it, or a pull on the ball, is seen.
            for _ in range(self.substeps):
                self._physics_step()
        else:
            # No contact is possible (exact: see ContactGate), so collision detection is off for
            # the period, and with nothing touching the ball no pull can build up and fade
            # within it: checking after the batch sees every event.
            opt = self._opt
            opt.disableflags |= _NO_CONTACT
            mujoco.mj_step(m, d, nstep=self.substeps)
            opt.disableflags &= ~_NO_CONTACT
            if self.ball_attached:
                self._check_release()
            if self._touching:
                self._check_contacts()
        self._end_period(slow)

    def step_physics(self) -> None:
        """Advance one physics step, for a flight controller outside the world that closes its
        loops at the physics rate (ArduPilot in the loop, one frame per step).  The world's own
        control-period work (the target's controller, the arms, the air, the geofence) runs at
        the start and the end of each control period as in :meth:`step`; contacts are checked
        every step."""
        if self._substep == 0:
            self._period_slow = self._begin_period()
        self._physics_step()
        self._substep += 1
        if self._substep == self.substeps:
            self._substep = 0
            self._end_period(self._period_slow)

    def _begin_period(self) -> bool:
        self._fly_target()
        self._drive_arms()
        slow = self._tick % self._air_every == 0
        self._tick += 1
        if slow:
            self._apply_air()
        return slow

    def _physics_step(self) -> None:
        d = self.data
        mujoco.mj_step(self.model, d)
        if self.ball_attached:
            self._check_release()
        if d.ncon or self._touching:
            self._check_contacts()

    def _end_period(self, slow: bool) -> None:
        if not math.isfinite(self._qacc.sum()):
            raise InvalidStateError(f"physics diverged at t={self.t:.3f} s")
        if slow:
            self._check_geofence()
            self._check_switches()

    def _fly_target(self) -> None:
        s = self.body_state(self.target_name)
        p_ref, v_ref = self._pattern.reference(self.t + self.dt_control)
        target = ControlTarget(v_W=v_ref, yaw=self._pattern.heading, p_W=p_ref)
        self._rotor_ctrl[self.target_name][:] = self._target_ctrl.update(target, s.p, s.v, s.R, s.omega)

    def _drive_arms(self) -> None:
        for arm in self._arm.values():
            cur = float(self.data.ctrl[arm["act"]])
            if cur != arm["target"]:
                step = arm["cfg"].speed_mps * self.dt_control
                self.data.ctrl[arm["act"]] = cur + max(-step, min(step, arm["target"] - cur))

    def _apply_air(self) -> None:
        loads = self._air_loads
        loads.turbulence_inputs(self._wind.mean_W, self._air_alt, self._air_speed)
        self._air_W = self._wind.step(self._air_alt, self._air_speed, self.data.xpos[self._air_bodies])
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, self._rod_body,
                                 self._rod_vel, 0)
        loads.apply(self._air_W, self._rod_vel)
        self._write_forces()

    def _write_forces(self) -> None:
        xfrc = self.data.xfrc_applied
        xfrc[:] = self._drag
        for b, f in self._external.items():
            xfrc[b, :3] += f

    # ---------------------------------------------------------------- experiment interventions
    def set_external_force(self, name: str, force_W) -> None:
        """Apply a constant force (N, world) at a free body's centre of mass until changed;
        ``None`` removes it.  For experiments: a hand pulling the ball, a push on a UAV."""
        b = self._free[name][2] if name in self._free else None
        if b is None:
            raise WorldError(f"no free body named {name!r}")
        if force_W is None:
            self._external.pop(b, None)
        else:
            f = np.asarray(force_W, dtype=float)
            if f.shape != (3,) or not np.isfinite(f).all():
                raise InvalidStateError(f"external force on {name} must be 3 finite numbers, got {force_W!r}")
            self._external[b] = f
        self._write_forces()

    def release_ball(self) -> None:
        """Detach the ball without a pull (as if the attachment failed)."""
        if self.ball_attached:
            self.data.eq_active[self._eq_ball] = 0
            self.ball_attached = False
            self.events.append(Event(self.t, EventKind.BALL_RELEASED, BALL, "released", 0.0))

    def set_ball_motion(self, p_W, v_W) -> None:
        """Place a detached ball at p_W moving at v_W (world, m and m/s)."""
        if self.ball_attached:
            raise WorldError("the ball is still attached to its rod; release it first")
        qa, va, _ = self._free[BALL]
        self.data.qpos[qa:qa + 3] = p_W
        self.data.qvel[va:va + 3] = v_W
        self.data.qvel[va + 3:va + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def set_rod_swing(self, angle_x: float, angle_y: float) -> None:
        """Swing the rod to angles (rad) about the target's x and y axes, ball at its end."""
        m, d = self.model, self.data
        for axis, a in (("x", angle_x), ("y", angle_y)):
            j = self._id(mujoco.mjtObj.mjOBJ_JOINT, f"{self.target_name}_rod_{axis}")
            d.qpos[m.jnt_qposadr[j]] = a
        mujoco.mj_kinematics(m, d)
        rod = self.scenario.target.rod
        tip = d.xpos[self._rod_body] + d.xmat[self._rod_body].reshape(3, 3) @ np.array(
            [0.0, 0.0, -rod.rod_length_m - rod.ball_diameter_m / 2])
        qa, va, _ = self._free[BALL]
        d.qpos[qa:qa + 3] = tip
        # Turned with the rod, so the ball's attachment point sits exactly on the rod's tip.
        d.qpos[qa + 3:qa + 7] = d.xquat[self._rod_body]
        mujoco.mj_forward(m, d)

    def rod_angles(self) -> tuple[float, float]:
        """Angles (rad) of the rod's two hinges."""
        m, d = self.model, self.data
        out = []
        for axis in ("x", "y"):
            j = self._id(mujoco.mjtObj.mjOBJ_JOINT, f"{self.target_name}_rod_{axis}")
            out.append(float(d.qpos[m.jnt_qposadr[j]]))
        return out[0], out[1]

    def attachment_force(self) -> float:
        """Force transmitted by the ball's attachment in the last physics step (N); 0 once off."""
        d = self.data
        if not self.ball_attached or d.ne < 3:
            return 0.0
        # Equality rows come first in MuJoCo's constraint list, and ball_attach is the only one.
        fx, fy, fz = d.efc_force[0:3].tolist()
        return math.sqrt(fx ** 2 + fy ** 2 + fz ** 2)

    def _check_release(self) -> None:
        force = self.attachment_force()
        if force > self.scenario.target.rod.detach_force_n:
            self.data.eq_active[self._eq_ball] = 0
            self.ball_attached = False
            self.events.append(Event(self.t, EventKind.BALL_RELEASED, BALL,
                                     f"pulled off with {force:.2f} N", force))

    def _contact_geoms(self) -> list[list[int]]:
        """The geom pair of each current contact, in MuJoCo's order."""
        d = self.data
        return d.contact.geom[:d.ncon].tolist()

    def _pair_codes(self, geoms: list[list[int]]) -> list[int]:
        """The owner-pair code of each contact of ``geoms``."""
        o = self._owner
        return [min(o[g1], o[g2]) * _PAIR_BASE + max(o[g1], o[g2]) for g1, g2 in geoms]

    def _check_contacts(self) -> None:
        geoms = self._contact_geoms()
        codes = self._pair_codes(geoms)
        now = set(codes)
        new = now - self._touching
        if new:
            for code in sorted(new):
                # The first contact of the pair names the geoms that touched.
                g1, g2 = geoms[codes.index(code)]
                lo, hi = divmod(code, _PAIR_BASE)
                if self._owner[g1] != lo:
                    g1, g2 = g2, g1
                self._contact_event(lo, hi, g1, g2)
        self._touching = now

    def _touch(self, o: int, geom: int) -> Touch:
        """The side of a contact that owner ``o`` touched with ``geom``."""
        if o >= _FIRST_UAV:
            i, manipulator = divmod(o - _FIRST_UAV, 2)
            return Touch(self.uav_names[i], Part.MANIPULATOR if manipulator else Part.AIRFRAME,
                         self._geom_names[geom])
        body, part = {_GROUND: ("ground", Part.GROUND), _OBJECT: ("object", Part.OBJECT),
                      _TARGET: (self.target_name, Part.DRONE), _ROD: (self.target_name, Part.ROD),
                      _BALL: (BALL, Part.BALL)}[o]
        return Touch(body, part, self._geom_names[geom])

    def _contact_event(self, a: int, b: int, ga: int, gb: int) -> None:
        """A new contact between owners a < b through geoms ga, gb: a touch-down on the ground,
        or a contact reported with both sides (ours first, as the higher owner)."""
        if a == _GROUND:
            if b >= _FIRST_UAV or b in (_BALL, _TARGET):
                subject = self._touch(b, gb).body
                if b >= _FIRST_UAV:
                    if not self._airborne[subject]:
                        return
                    self._airborne[subject] = False
                self.events.append(Event(self.t, EventKind.GROUND_CONTACT, subject, "touched ground"))
            return
        first, second = self._touch(b, gb), self._touch(a, ga)
        self.events.append(Event(self.t, EventKind.CONTACT, first.body, f"{first} touched {second}",
                                 contact=(first, second)))

    def _check_geofence(self) -> None:
        ar = self.scenario.arena
        for n in self.uav_names:
            x, y, z = self._qpos_qvel[n][0][:3].tolist()
            if z > self.layout.gear_height[n] + 0.3:
                self._airborne[n] = True
            out = abs(x) > ar.size_x / 2 or abs(y) > ar.size_y / 2 or z > ar.height
            if out and not self._outside[n]:
                self.events.append(Event(self.t, EventKind.GEOFENCE_BREACH, n,
                                         f"at ({x:.1f}, {y:.1f}, {z:.1f}) m"))
            self._outside[n] = out

    def _check_switches(self) -> None:
        for n in self._switch_closed:
            closed = self.grab_switch(n)
            if closed and not self._switch_closed[n]:
                self.events.append(Event(self.t, EventKind.GRAB_SWITCH_CLOSED, n, "ball in the basket"))
            self._switch_closed[n] = closed

    def roles(self) -> dict[str, Role]:
        return {u.name: u.role for u in self.scenario.uavs}

"""The dry-run vehicle: the :class:`Vehicle` interface on a desk.  It arms nothing and moves
nowhere (the camera is held, or the video was recorded elsewhere): it stays at a fixed pose,
switches modes at once, and records and prints every command with the MAVLink message the bridge
would send for it."""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Callable, TextIO

import numpy as np

from aircatch.geometry.rotations import yaw_to_quat
from aircatch.messages import BodyVelocityCommand, PositionCommand, VehicleState
from aircatch.vehicle import mavlink_messages as mm
from aircatch.vehicle.frames import enu_to_ned, flu_to_frd, yaw_enu_to_ned, yaw_rate_enu_to_ned
from aircatch.vehicle.interface import FlightMode, Vehicle


@dataclass(frozen=True)
class RecordedCommand:
    """One command the dry run would have sent."""

    t: float
    kind: str                 # takeoff, velocity, position, hold, land, arm
    values: tuple             # velocity: (fwd, left, up, yaw_rate); position: (x, y, z, yaw)
    mission_state: str = ""


class DryRunVehicle(Vehicle):
    """A stationary vehicle that records commands.

    Parameters
    ----------
    name : the UAV.
    p_W, yaw : its pose (m, rad, world ENU).
    clock : mission time.
    out : where to print (None: silent).
    label : callable giving the mission state, printed with each command.
    has_arm : accept arm commands and report an open grab switch.
    """

    def __init__(self, name: str, p_W, yaw: float, clock: Callable[[], float], out: TextIO | None = sys.stdout,
                 label: Callable[[], str] = lambda: "", has_arm: bool = False) -> None:
        self.name = name
        self.p_W = np.asarray(p_W, float)
        self.yaw = float(yaw)
        self.clock = clock
        self.out = out
        self.label = label
        self.has_arm = has_arm
        self._mode = FlightMode.DISARMED
        self._armed = False
        self._ext = 0.0
        self.commands: list[RecordedCommand] = []

    def _record(self, kind: str, values: tuple, text: str) -> None:
        t = self.clock()
        st = self.label()
        self.commands.append(RecordedCommand(t, kind, values, st))
        if self.out is not None:
            print(f"{t:8.3f} {self.name} {text}" + (f"  [{st}]" if st else ""), file=self.out, flush=True)

    # --------------------------------------------------------------------- Vehicle interface
    def state(self) -> VehicleState:
        return VehicleState(t=self.clock(), p_W=self.p_W.copy(), v_W=np.zeros(3), q_WB=yaw_to_quat(self.yaw),
                            omega_B=np.zeros(3), armed=self._armed)

    def mode(self) -> FlightMode:
        return self._mode

    def arm_and_takeoff(self, altitude_m: float) -> None:
        self._record("takeoff", (altitude_m,),
                     f"TAKEOFF would set GUIDED, arm and take off to {altitude_m:.1f} m (dry run: not armed)")
        self._mode = FlightMode.HOLD

    def send_body_velocity(self, cmd: BodyVelocityCommand) -> None:
        f, l, u = (float(x) for x in cmd.v_B)
        vx, vy, vz = flu_to_frd(cmd.v_B)
        self._record("velocity", (f, l, u, float(cmd.yaw_rate)),
                     f"VEL fwd {f:+.2f} left {l:+.2f} up {u:+.2f} m/s yaw {math.degrees(cmd.yaw_rate):+6.1f} deg/s"
                     f" | SET_POSITION_TARGET_LOCAL_NED frame {mm.mav.MAV_FRAME_BODY_OFFSET_NED} "
                     f"mask {mm.MASK_VELOCITY_YAW_RATE} vx {vx:+.2f} vy {vy:+.2f} vz {vz:+.2f} "
                     f"yaw_rate {yaw_rate_enu_to_ned(cmd.yaw_rate):+.3f}")
        self._mode = FlightMode.GUIDED_VELOCITY

    def send_position(self, cmd: PositionCommand) -> None:
        x, y, z = (float(a) for a in cmd.p_W)
        yaw = self.yaw if cmd.yaw is None else float(cmd.yaw)
        n, e, d = enu_to_ned(cmd.p_W)
        self._record("position", (x, y, z, yaw),
                     f"POS x {x:+.2f} y {y:+.2f} z {z:+.2f} m yaw {math.degrees(yaw):+6.1f} deg"
                     f" | SET_POSITION_TARGET_LOCAL_NED frame {mm.mav.MAV_FRAME_LOCAL_NED} mask "
                     f"{mm.MASK_POSITION_YAW} n {n:+.2f} e {e:+.2f} d {d:+.2f} (from the world origin) "
                     f"yaw {yaw_enu_to_ned(yaw):+.3f}")
        self._mode = FlightMode.GUIDED_POSITION

    def hold(self) -> None:
        self._record("hold", (), "HOLD at the current position")
        self._mode = FlightMode.HOLD

    def land(self) -> None:
        self._record("land", (), "LAND would set mode LAND (9)")
        self._mode = FlightMode.LANDED

    def lidar_altitude(self) -> float:
        return float(self.p_W[2])

    def set_arm_extension(self, extension_m: float) -> None:
        if not self.has_arm:
            super().set_arm_extension(extension_m)
        if abs(extension_m - self._ext) > 1e-6:
            self._ext = float(extension_m)
            self._record("arm", (self._ext,), f"ARM extend to {self._ext:.2f} m (MAV_CMD_DO_SET_SERVO)")

    @property
    def arm_extension_commanded(self) -> float:
        return self._ext

    def grab_switch(self) -> bool:
        if not self.has_arm:
            return super().grab_switch()
        return False

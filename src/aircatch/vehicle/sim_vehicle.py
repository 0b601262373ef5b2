"""The simulated vehicle: the :class:`Vehicle` interface over the simulated world and autopilot."""

from __future__ import annotations

import math

import numpy as np

from aircatch.config.models import UavConfig
from aircatch.control.mass_properties import vehicle_inertia
from aircatch.geometry.rotations import quat_to_rows
from aircatch.messages import BodyVelocityCommand, PositionCommand, VehicleState
from aircatch.sensors.camera_pose import ArmEstimate, CameraMountModel, EstimatedCameraPose
from aircatch.sensors.lidar import Lidar
from aircatch.sensors.own_state import OwnStateSensor, to_vehicle_state
from aircatch.sensors.wind_estimate import WindEstimator
from aircatch.vehicle.autopilot import Autopilot
from aircatch.vehicle.interface import FlightMode, Vehicle
from aircatch.world.world import World


class SimVehicle(Vehicle):
    """One of our UAVs in the simulated world.  :meth:`control_tick` runs the autopilot once and
    must be called every control period, before :meth:`World.step`."""

    def __init__(self, world: World, cfg: UavConfig, rng: np.random.Generator) -> None:
        self.world = world
        self.cfg = cfg
        self.name = cfg.name
        self.autopilot = Autopilot(cfg.airframe, cfg.autopilot, world.dt_control, vehicle_inertia(cfg))
        self._sensor = OwnStateSensor(cfg.sensors, world.dt_control, rng)
        self._lidar = Lidar(cfg.sensors, rng)
        # Its own child stream (rng.spawn leaves rng's stream, and so the lidar's draws, as they were).
        self._wind = WindEstimator(cfg.sensors.wind_estimate, world.dt_control, rng.spawn(1)[0])
        self._est = None
        self._R_est: tuple[float, ...] = ()
        self._yaw_est = 0.0
        # The arm extension last commanded (m): what the agent knows of its arm.
        self.arm_command_m = 0.0
        self._measure()

    def _measure(self) -> None:
        s = self.world.body_state(self.name)
        self._est = self._sensor.measure(s.p, s.v, s.q, s.omega)
        q = self._est[2]
        # A noise-free sensor hands the true quaternion through: its matrix is already known.
        self._R_est = s.R if q is s.q else quat_to_rows(q)
        self._yaw_est = math.atan2(self._R_est[3], self._R_est[0])
        self._wind.update(self._armed(), s.v, self.world.air_velocity(self.name), s.R, self._R_est, self._est[1])

    def _armed(self) -> bool:
        """Armed, and so flying or about to: what the own-state report calls armed and what
        switches the wind estimate's drag fusion on."""
        return self.autopilot.mode not in (FlightMode.DISARMED, FlightMode.LANDED)

    def _yaw(self) -> float:
        return self._yaw_est

    def control_tick(self) -> None:
        self._measure()
        p, v, _, omega = self._est
        thrusts = self.autopilot.update(self.world.t, p, v, self._R_est, omega, self._yaw_est)
        self.world.set_rotor_thrusts(self.name, thrusts)

    def camera_poses(self) -> dict[str, EstimatedCameraPose]:
        """How this UAV's agent poses each of its cameras: from its own state estimate, the
        mounts as calibrated and the arm extension estimated from its commands (one arm
        estimate shared by the cameras)."""
        m = self.cfg.manipulator
        arm = None if m is None else ArmEstimate(m.speed_mps, m.stroke_m)
        return {c.name: EstimatedCameraPose(CameraMountModel(c, m), self.state, arm, lambda: self.arm_command_m)
                for c in self.cfg.cameras}

    # ------------------------------------------------------------------- Vehicle interface
    def state(self) -> VehicleState:
        p, v, q, omega = self._est
        return to_vehicle_state(self.world.t, p, v, q, omega,
                                armed=self._armed())

    def mode(self) -> FlightMode:
        return self.autopilot.mode

    def arm_and_takeoff(self, altitude_m: float) -> None:
        self.autopilot.arm_and_takeoff(self.world.t, self._est[0], self._yaw(), altitude_m)

    def send_body_velocity(self, cmd: BodyVelocityCommand) -> None:
        self.autopilot.body_velocity(cmd, self._yaw())

    def send_position(self, cmd: PositionCommand) -> None:
        self.autopilot.position(cmd, self._yaw())

    def hold(self) -> None:
        self.autopilot.hold(self._est[0], self._yaw())

    def land(self) -> None:
        self.autopilot.land(self._est[0], self._est[1])

    def wind_estimate(self) -> np.ndarray | None:
        return self._wind.estimate()

    def lidar_altitude(self) -> float:
        return self._lidar.measure(self.world.lidar_range(self.name))

    def set_arm_extension(self, extension_m: float) -> None:
        if not self.world.has_arm(self.name):
            super().set_arm_extension(extension_m)
        self.world.set_arm_extension(self.name, extension_m)
        self.arm_command_m = float(extension_m)

    def grab_switch(self) -> bool:
        if not self.world.has_arm(self.name):
            return super().grab_switch()
        return self.world.grab_switch(self.name)

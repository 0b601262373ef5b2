"""The vehicle interface: what mission code may ask of an autopilot.

Two implementations share it: :class:`aircatch.vehicle.sim_vehicle.SimVehicle` (the simulated
ArduCopter-like autopilot) and the MAVLink bridge to a real ArduPilot vehicle.  Mission code sees
only this interface, so it runs unchanged on both.
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod

import numpy as np

from aircatch.messages import BodyVelocityCommand, PositionCommand, VehicleState


class FlightMode(enum.Enum):
    """Autopilot modes, named after ArduCopter's where one exists."""

    DISARMED = "disarmed"
    TAKEOFF = "takeoff"          # GUIDED, climbing to the take-off altitude
    GUIDED_VELOCITY = "guided_velocity"
    GUIDED_POSITION = "guided_position"
    HOLD = "hold"                # GUIDED with no fresh set-point: stopped, holding position
    LAND = "land"
    LANDED = "landed"            # on the ground, disarmed by the land detector


class Vehicle(ABC):
    """One UAV's autopilot as the onboard software sees it."""

    name: str

    @abstractmethod
    def state(self) -> VehicleState:
        """Own state as the autopilot reports it."""

    @abstractmethod
    def mode(self) -> FlightMode:
        """Current flight mode."""

    @abstractmethod
    def arm_and_takeoff(self, altitude_m: float) -> None:
        """Arm and climb to ``altitude_m`` above the take-off point, then hold."""

    @abstractmethod
    def send_body_velocity(self, cmd: BodyVelocityCommand) -> None:
        """Fly at a body-frame velocity (forward, left, up) with a yaw rate; must be re-sent
        faster than the set-point time-out or the vehicle stops."""

    @abstractmethod
    def send_position(self, cmd: PositionCommand) -> None:
        """Fly to a world position and hold it."""

    @abstractmethod
    def hold(self) -> None:
        """Stop and hold the current position."""

    @abstractmethod
    def land(self) -> None:
        """Descend and disarm on the ground."""

    @abstractmethod
    def lidar_altitude(self) -> float:
        """Range below the vehicle from the downward lidar (m); inf when out of range."""

    def wind_estimate(self) -> np.ndarray | None:
        """The autopilot's estimate of the horizontal wind where the vehicle flies (m/s, world,
        the way the air moves, z = 0), or None where it has none (no drag model, on the ground)."""
        return None

    def set_arm_extension(self, extension_m: float) -> None:
        """Extend the manipulator's rack to ``extension_m`` (m); vehicles without one refuse."""
        raise NotImplementedError(f"{self.name} has no manipulator")

    def grab_switch(self) -> bool:
        """State of the basket's grab switch; vehicles without one refuse."""
        raise NotImplementedError(f"{self.name} has no grab switch")

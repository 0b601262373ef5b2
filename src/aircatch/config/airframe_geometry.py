"""Where a UAV's parts sit when it stands on the ground, from its configuration alone: the world
builds its model from it, and the onboard runner places the autopilot's EKF origin with it."""

from __future__ import annotations

import math

from aircatch.config.models import ManipulatorConfig, UavConfig

# The landing gear's clearance below the lowest part it protects (m).
GEAR_CLEARANCE_M = 0.03


def _manipulator_low_point(m: ManipulatorConfig) -> float:
    return m.mount_m[2] - (m.ring_inner_radius_m + 2 * m.ring_tube_radius_m) - \
        m.basket_depth_m * math.sin(math.radians(m.basket_tilt_deg))


def gear_height(u: UavConfig) -> float:
    """Height of the body origin above the ground when landed: the landing gear clears the
    body and, for a grabber, the lowest point of its basket."""
    low = -u.airframe.body_size_m[2] / 2
    if u.manipulator is not None:
        low = min(low, _manipulator_low_point(u.manipulator))
    return -low + GEAR_CLEARANCE_M


def boot_position(u: UavConfig) -> tuple[float, float, float]:
    """Where the autopilot's IMU (the body origin) is when the UAV stands at its start: ArduPilot
    sets its EKF origin there, so its local positions are measured from this point."""
    x, y, z = u.start_m
    return (float(x), float(y), float(z) + gear_height(u))

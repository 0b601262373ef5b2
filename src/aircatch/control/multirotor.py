"""Cascaded multirotor controller in the manner of ArduCopter's GUIDED mode: the airframe's
geometry (rotor layout, mixer, torque limits) and the controller built from the configs.  The
cascade itself, run every control tick, is compiled: :mod:`aircatch.control.cascade`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from aircatch.config.models import AirframeConfig, AutopilotConfig
from aircatch.control.cascade import Cascade

G = 9.81


class ControlTarget(NamedTuple):
    """What the outer loop tracks this tick: a velocity (m/s, world ENU), optionally a position to
    close on (its P term adds to the velocity), a heading (rad) and a yaw-rate feed-forward
    (rad/s).  Horizontal acceleration feed-forward comes from shaping the velocity target.
    A named tuple: four are built every control period, at a third of a dataclass's cost."""

    v_W: tuple[float, float, float]
    yaw: float
    p_W: tuple[float, float, float] | None = None
    yaw_rate_ff: float = 0.0
    # LAND's descent: a lean request then does not call for the attitude's share of the
    # collective (ArduCopter's update_throttle_mix, flightmode->is_landing()).
    landing: bool = False


def rotor_layout(af: AirframeConfig) -> tuple[np.ndarray, np.ndarray]:
    """Rotor positions (4, 3) in the body frame and spin signs (+1 counter-clockwise seen from
    above), X configuration: front-left, rear-left, rear-right, front-right."""
    a = af.arm_length_m / math.sqrt(2.0)
    pos = np.array([[a, a, 0.0], [-a, a, 0.0], [-a, -a, 0.0], [a, -a, 0.0]])
    spin = np.array([1.0, -1.0, 1.0, -1.0])
    return pos, spin


def max_rotor_thrust(af: AirframeConfig) -> float:
    """Thrust of one rotor at full throttle (N), from the thrust-to-weight ratio."""
    return af.thrust_to_weight * af.mass_kg * G / 4.0


def mixer_matrix(af: AirframeConfig) -> np.ndarray:
    """Inverse of the allocation [T, tau_x, tau_y, tau_z] = A f, so f = M [T, tau]."""
    pos, spin = rotor_layout(af)
    A = np.vstack([np.ones(4), pos[:, 1], -pos[:, 0], -spin * af.moment_constant_m])
    return np.linalg.inv(A)


class MultirotorController(Cascade):
    """One vehicle's cascade from a :class:`ControlTarget` to four rotor thrusts, for an airframe
    and its autopilot settings; the per-tick arithmetic is :class:`~aircatch.control.cascade.Cascade`.

    ``update(target, p, v, R, omega)`` takes the state as plain floats: position and velocity in
    the world frame, the rotation matrix R_WB (row-major 9-tuple) and the body rates.
    """

    def __init__(self, airframe: AirframeConfig, autopilot: AutopilotConfig, dt: float,
                 inertia: tuple[float, float, float] | None = None) -> None:
        self.af = airframe
        self.ap = autopilot
        # The inertia the rate loop is tuned for; the airframe's own unless a payload adds to it.
        J = airframe.inertia_kgm2 if inertia is None else inertia
        t_max = max_rotor_thrust(airframe)
        M = tuple(tuple(float(x) for x in row) for row in mixer_matrix(airframe))
        # Largest roll/pitch/yaw torques the rotors can give about the hover point (N m).
        pos, _ = rotor_layout(airframe)
        arm_y, arm_x = float(np.abs(pos[:, 1]).max()), float(np.abs(pos[:, 0]).max())
        tau_max = (2 * t_max * arm_y, 2 * t_max * arm_x, 2 * t_max * airframe.moment_constant_m)
        # Angular acceleration the attitude loop may ask for: a share of what the torque gives,
        # the rest kept for holding the collective (ArduCopter's ATC_ACCEL_*_MAX).
        share = autopilot.attitude_accel_share
        alpha_max = tuple(share * t / j for t, j in zip(tau_max, J))
        gains = {k: float(getattr(autopilot, k)) for k in _GAINS}
        super().__init__(dt, airframe.mass_kg, t_max, math.tan(math.radians(autopilot.max_tilt_deg)),
                         math.radians(autopilot.max_yaw_rate_deg_s), tuple(float(j) for j in J),
                         tau_max, alpha_max, M, gains)


# The AutopilotConfig fields the cascade reads.
_GAINS = ("pos_xy_p", "pos_z_p", "max_speed_xy_mps", "max_speed_z_mps", "accel_xy_max_mps2",
          "jerk_xy_max_mps3", "accel_z_max_mps2", "vel_xy_p", "vel_xy_i", "vel_xy_d",
          "vel_xy_imax_mps2", "vel_z_p", "vel_z_i", "angle_p", "yaw_p", "rate_rp_p", "rate_rp_i",
          "rate_rp_d", "rate_rp_imax", "rate_yaw_p", "yaw_headroom",
          "throttle_mix_min", "throttle_mix_max")

"""The MAVLink messages the bridge sends and how ArduCopter reads them, in one place for the
bridge (:mod:`aircatch.vehicle.mavlink_vehicle`), the simulator's endpoint
(:mod:`aircatch.vehicle.copter_endpoint`) and the tests.

Facts used, from ArduPilot's "Copter Commands in Guided Mode"
(https://ardupilot.org/dev/docs/copter-commands-in-guided-mode.html) and ArduCopter's
GCS_Mavlink.cpp:

* SET_POSITION_TARGET_LOCAL_NED ``type_mask`` bits mark fields to *ignore*: bit 1 PosX ... bit 9
  AccZ, bit 11 yaw, bit 12 yaw rate (bit 10, FORCE_SET, is not used by ArduPilot).  The page's
  examples: "Use Velocity" 0x0DC7 (3527), "Use Position" 0x0DF8 (3576), and "rotate clock-wise at
  10deg/sec (velocity of zero)" with mask 1479 = 0x05C7 and yaw_rate +0.174: velocity and yaw rate
  used, a positive yaw rate turns clockwise.
* MAV_FRAME_BODY_OFFSET_NED (9): "Velocity and Acceleration are relative to the current vehicle
  heading. Use this to specify the speed forward, right and down"; GCS_Mavlink.cpp rotates them
  with ``rotate_body_frame_to_NE`` (yaw only: roll and pitch removed).
* MAV_FRAME_LOCAL_NED (1): positions relative to the EKF origin, north, east, down (m).
* Velocity set-points "should be re-sent every second (the vehicle will stop after 3 seconds if no
  command is received)".
* Units: m, m/s, rad, rad/s.

So the body-velocity set-point is mask 0x05C7 (1479) in frame 9: the brief's 0x07C7 (1991) also
sets bit 10 (POSITION_TARGET_TYPEMASK_FORCE_SET, 512), which asks for "force instead of
acceleration"; ArduCopter ignores it while accelerations are ignored, but it is not what the
documentation uses, so it is not sent.

WIND (ardupilotmega, id 168), from ArduPilot's source: the AHRS wind estimate ``wind`` is NED,
"positive is air moving in the direction of the axis" (NavEKF3::getWind; EKF3 leaves ``wind.z``
0), and GCS_MAVLINK_Copter::send_wind (ArduCopter/GCS_Mavlink.cpp, as Plane's and Blimp's) sends
``direction = degrees(atan2f(-wind.y, -wind.x))``, the way the wind comes *from*, clockwise from
north, ``speed = wind.length()``, ``speed_z = wind.z``.  It is in the EXTRA3 stream group.
"""

from __future__ import annotations

import math
import os

os.environ.setdefault("MAVLINK20", "1")  # BUTTON_CHANGE and NAMED_VALUE_* need MAVLink 2

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

from aircatch.messages import BodyVelocityCommand, PositionCommand  # noqa: E402
from aircatch.vehicle.frames import (  # noqa: E402
    enu_to_ned, flu_to_frd, ned_to_enu, yaw_enu_to_ned, yaw_rate_enu_to_ned)

# --------------------------------------------------------------------------- ArduCopter modes
# ArduCopter's custom_mode numbers (pymavlink mode_mapping_acm; ArduCopter mode.h).
COPTER_MODE_STABILIZE = 0
COPTER_MODE_GUIDED = 4
COPTER_MODE_LOITER = 5
COPTER_MODE_RTL = 6
COPTER_MODE_LAND = 9
COPTER_MODE_BRAKE = 17
COPTER_MODE_NAMES = {0: "STABILIZE", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
                     9: "LAND", 16: "POSHOLD", 17: "BRAKE", 21: "SMART_RTL"}

# ------------------------------------------------------------------------------- type masks
_T = mav
IGNORE_POS = _T.POSITION_TARGET_TYPEMASK_X_IGNORE | _T.POSITION_TARGET_TYPEMASK_Y_IGNORE | \
    _T.POSITION_TARGET_TYPEMASK_Z_IGNORE
IGNORE_VEL = _T.POSITION_TARGET_TYPEMASK_VX_IGNORE | _T.POSITION_TARGET_TYPEMASK_VY_IGNORE | \
    _T.POSITION_TARGET_TYPEMASK_VZ_IGNORE
IGNORE_ACC = _T.POSITION_TARGET_TYPEMASK_AX_IGNORE | _T.POSITION_TARGET_TYPEMASK_AY_IGNORE | \
    _T.POSITION_TARGET_TYPEMASK_AZ_IGNORE
IGNORE_YAW = _T.POSITION_TARGET_TYPEMASK_YAW_IGNORE
IGNORE_YAW_RATE = _T.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
FORCE_SET = _T.POSITION_TARGET_TYPEMASK_FORCE_SET

# Velocity (forward, right, down) and yaw rate used; position, acceleration and yaw ignored.
MASK_VELOCITY_YAW_RATE = IGNORE_POS | IGNORE_ACC | IGNORE_YAW
# Position and yaw used.
MASK_POSITION_YAW = IGNORE_VEL | IGNORE_ACC | IGNORE_YAW_RATE
# Position only (ArduCopter then yaws as WP_YAW_BEHAVIOR says).
MASK_POSITION = IGNORE_VEL | IGNORE_ACC | IGNORE_YAW | IGNORE_YAW_RATE
assert MASK_VELOCITY_YAW_RATE == 0x05C7 == 1479
assert MASK_POSITION_YAW == 0x09F8 == 2552
assert MASK_POSITION == 0x0DF8 == 3576

# Downward rangefinder orientation (RNGFND1_ORIENT = 25).
ROTATION_DOWN = mav.MAV_SENSOR_ROTATION_PITCH_270


def body_velocity_message(cmd: BodyVelocityCommand, target_system: int, target_component: int,
                          time_boot_ms: int) -> mav.MAVLink_set_position_target_local_ned_message:
    """SET_POSITION_TARGET_LOCAL_NED for a heading-frame velocity and a yaw rate.

    ``cmd.v_B`` (forward, left, up) -> (vx, vy, vz) = (forward, right, down) in
    MAV_FRAME_BODY_OFFSET_NED; ``cmd.yaw_rate`` counter-clockwise positive -> ``yaw_rate``
    clockwise positive.
    """
    vx, vy, vz = (float(x) for x in flu_to_frd(cmd.v_B))
    return mav.MAVLink_set_position_target_local_ned_message(
        int(time_boot_ms) & 0xFFFFFFFF, target_system, target_component,
        mav.MAV_FRAME_BODY_OFFSET_NED, MASK_VELOCITY_YAW_RATE,
        0.0, 0.0, 0.0, vx, vy, vz, 0.0, 0.0, 0.0, 0.0, yaw_rate_enu_to_ned(cmd.yaw_rate))


def position_message(p_W, yaw_enu: float | None, origin_W, target_system: int, target_component: int,
                     time_boot_ms: int) -> mav.MAVLink_set_position_target_local_ned_message:
    """SET_POSITION_TARGET_LOCAL_NED for a world position (ENU, m) and a heading (ENU, rad; None
    leaves the yaw to the autopilot) in MAV_FRAME_LOCAL_NED relative to the EKF origin, which
    lies at ``origin_W`` in the world."""
    n, e, d = (float(x) for x in enu_to_ned(np.asarray(p_W, float) - np.asarray(origin_W, float)))
    mask = MASK_POSITION if yaw_enu is None else MASK_POSITION_YAW
    yaw = 0.0 if yaw_enu is None else yaw_enu_to_ned(yaw_enu)
    return mav.MAVLink_set_position_target_local_ned_message(
        int(time_boot_ms) & 0xFFFFFFFF, target_system, target_component,
        mav.MAV_FRAME_LOCAL_NED, mask, n, e, d, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, yaw, 0.0)


def position_command_message(cmd: PositionCommand, origin_W, target_system: int,
                             target_component: int, time_boot_ms: int):
    return position_message(cmd.p_W, cmd.yaw, origin_W, target_system, target_component, time_boot_ms)


def command_long(command: int, target_system: int, target_component: int, *params: float,
                 confirmation: int = 0) -> mav.MAVLink_command_long_message:
    p = [float(x) for x in params] + [0.0] * (7 - len(params))
    return mav.MAVLink_command_long_message(target_system, target_component, command, confirmation, *p)


def set_mode_command(custom_mode: int, target_system: int, target_component: int, confirmation: int = 0):
    """MAV_CMD_DO_SET_MODE: param1 MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 the ArduCopter mode."""
    return command_long(mav.MAV_CMD_DO_SET_MODE, target_system, target_component,
                        mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode, confirmation=confirmation)


def arm_command(arm: bool, target_system: int, target_component: int, force: bool = False,
                confirmation: int = 0):
    """MAV_CMD_COMPONENT_ARM_DISARM: param1 1 arm / 0 disarm; param2 21196 forces it."""
    return command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, target_system, target_component,
                        1.0 if arm else 0.0, 21196.0 if force else 0.0, confirmation=confirmation)


def takeoff_command(altitude_m: float, target_system: int, target_component: int, confirmation: int = 0):
    """MAV_CMD_NAV_TAKEOFF in GUIDED: param7 the altitude above home (m)."""
    return command_long(mav.MAV_CMD_NAV_TAKEOFF, target_system, target_component,
                        0, 0, 0, 0, 0, 0, float(altitude_m), confirmation=confirmation)


def set_servo_command(channel: int, pwm: int, target_system: int, target_component: int,
                      confirmation: int = 0):
    """MAV_CMD_DO_SET_SERVO: param1 the servo output number, param2 the PWM (us)."""
    return command_long(mav.MAV_CMD_DO_SET_SERVO, target_system, target_component,
                        int(channel), int(pwm), confirmation=confirmation)


def message_interval_command(message_id: int, rate_hz: float, target_system: int,
                             target_component: int, confirmation: int = 0):
    """MAV_CMD_SET_MESSAGE_INTERVAL: param1 the message id, param2 the interval (us)."""
    return command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, target_system, target_component,
                        message_id, 1e6 / rate_hz, confirmation=confirmation)


def wind_message(wind_W) -> mav.MAVLink_wind_message:
    """WIND for a wind ``wind_W`` (3,) (m/s, world ENU, the way the air moves), encoded as
    ArduPilot's send_wind encodes its NED estimate (module docstring)."""
    n, e, d = (float(x) for x in enu_to_ned(wind_W))
    return mav.MAVLink_wind_message(math.degrees(math.atan2(-e, -n)), math.sqrt(n * n + e * e + d * d), d)


def wind_from_message(msg) -> np.ndarray:
    """The horizontal wind (3,) (m/s, world ENU, the way the air moves, z = 0) of a WIND message:
    the inverse of :func:`wind_message`.  ``speed_z`` is left out: EKF3 does not estimate it and
    :meth:`Vehicle.wind_estimate` is horizontal.

    Raises
    ------
    ValueError
        If the direction or the speed is not finite, or the speed is negative (a length never is).
    """
    direction, speed = float(msg.direction), float(msg.speed)
    if not (math.isfinite(direction) and math.isfinite(speed) and speed >= 0.0):
        raise ValueError(f"WIND with direction {direction} deg and speed {speed} m/s is not a wind")
    a = math.radians(direction)
    # The air moves the opposite way to where it comes from.
    return ned_to_enu((-speed * math.cos(a), -speed * math.sin(a), 0.0))


def message_id(name: str) -> int:
    """Numeric id of a MAVLink message name (KeyError names it if unknown)."""
    mid = getattr(mav, f"MAVLINK_MSG_ID_{name}", None)
    if mid is None:
        raise KeyError(f"unknown MAVLink message {name!r}")
    return int(mid)


def parser(src_system: int = 255, src_component: int = 0) -> mav.MAVLink:
    """A MAVLink 2 encoder/decoder not bound to a connection (``parse_buffer``, ``msg.pack``)."""
    m = mav.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
    m.robust_parsing = True
    return m

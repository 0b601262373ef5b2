"""ArduPilot's JSON physics interface for one UAV of our world: its servo packets in, the
vehicle's state out (``shared/ardupilot-sitl/JSON-interface.md``; ArduPilot's
``libraries/SITL/SIM_JSON.cpp``).

ArduCopter, started with ``--model JSON``, sends one binary servo packet per physics frame and
waits for a JSON line with the state after that frame: time stamp, body rates and specific force
(FRD), position and velocity (NED, from its home) and attitude (quaternion, FRD -> NED).  It then
simulates its own IMU, GPS, compass and barometer from that state and runs its real EKF and
controllers on them.  This module is the packets and the arithmetic: frames, the motors' order
and the thrust curve.  The lock-step and the processes are :mod:`aircatch.experiments.ardupilot_sitl`.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from aircatch.config.models import AirframeConfig
from aircatch.control.multirotor import max_rotor_thrust
from aircatch.errors import AircatchError

SERVO_MAGIC_16 = 18458
SERVO_MAGIC_32 = 29569
_SERVO_16 = struct.Struct("<HHI16H")
_SERVO_32 = struct.Struct("<HHI32H")

# ArduCopter's quad "H" frame (FRAME_CLASS 1, FRAME_TYPE 3) is its X geometry with every
# propeller turning the other way, which is our airframe's (control/multirotor.py rotor_layout:
# front-left counter-clockwise).  Its motors 1-4 sit front-right (CW), rear-left (CW), front-left
# (CCW) and rear-right (CCW) (AP_MotorsMatrix.cpp, MOTOR_FRAME_TYPE_H); our rotors are ordered
# front-left, rear-left, rear-right, front-right.  So our rotor i takes servo output
# _MOTOR_OUTPUT[i] (0-based).
FRAME_CLASS_QUAD = 1
FRAME_TYPE_H = 3
_MOTOR_OUTPUT = (2, 1, 3, 0)

# The ESC's PWM range, set as MOT_PWM_MIN / MOT_PWM_MAX so that ArduPilot and this model agree.
PWM_MIN = 1000
PWM_MAX = 2000
# A propeller's thrust against the ESC's command u in [0, 1]: T = T_max ((1 - e) u + e u^2), the
# curve ArduPilot's MOT_THST_EXPO linearises (its default 0.65 suits 10-inch propellers, as our
# IRIS-like airframe's); set as MOT_THST_EXPO, ArduPilot's thrust demand maps linearly to thrust.
THRUST_EXPO = 0.65

# Physics frames per second with ArduPilot in the loop: SIM_JSON reads one IMU sample per frame,
# and ArduCopter refuses to arm with its gyro sampled below 1.8 times its 400 Hz main loop
# ("Gyro rate < loop rate x1.8", 720 Hz); 800 Hz also gives each main-loop pass exactly two
# frames.  (Its own SITL models run at 1200 Hz: two thirds of that cost here is the difference
# between keeping real time with two UAVs on two cores and not.)
FRAME_RATE_HZ = 800.0


class ArdupilotLinkError(AircatchError):
    """ArduPilot's JSON link broke: a bad packet, a lost instance, a port in use."""


@dataclass(frozen=True)
class ServoFrame:
    """One servo packet: ArduPilot's frame rate and count, and its outputs' PWM (us)."""

    frame_rate_hz: int
    frame_count: int
    pwm: tuple[int, ...]


def parse_servo_packet(data: bytes) -> ServoFrame:
    """A servo packet (16 or 32 channels, told by its magic); raises on anything else."""
    if len(data) == _SERVO_16.size and struct.unpack_from("<H", data)[0] == SERVO_MAGIC_16:
        magic, rate, count, *pwm = _SERVO_16.unpack(data)
    elif len(data) == _SERVO_32.size and struct.unpack_from("<H", data)[0] == SERVO_MAGIC_32:
        magic, rate, count, *pwm = _SERVO_32.unpack(data)
    else:
        raise ArdupilotLinkError(f"not an ArduPilot servo packet ({len(data)} bytes)")
    return ServoFrame(rate, count, tuple(pwm))


def motor_command(pwm: int) -> float:
    """ESC command in [0, 1] of a PWM (us); an output that is off (0) or below range is 0."""
    return min(max((pwm - PWM_MIN) / (PWM_MAX - PWM_MIN), 0.0), 1.0)


def rotor_thrusts(frame: ServoFrame, airframe: AirframeConfig) -> list[float]:
    """Our four rotors' thrust commands (N), in our rotor order, from ArduCopter's motor outputs."""
    t_max = max_rotor_thrust(airframe)
    out = []
    for k in _MOTOR_OUTPUT:
        u = motor_command(frame.pwm[k])
        out.append(t_max * ((1.0 - THRUST_EXPO) * u + THRUST_EXPO * u * u))
    return out


def servo_pwm(frame: ServoFrame, channel: int) -> int:
    """PWM (us) of servo output ``channel`` (1-based), 0 if the packet does not carry it."""
    return frame.pwm[channel - 1] if 1 <= channel <= len(frame.pwm) else 0


@dataclass(frozen=True)
class PhysicsState:
    """What our world tells ArduPilot after a frame, in our frames (ENU world, FLU body), as
    plain floats: a frame is built 1200 times a simulated second per UAV."""

    t: float
    p_W: tuple[float, float, float]          # body origin (m)
    v_W: tuple[float, float, float]          # (m/s)
    R_WB: tuple[float, ...]                  # body FLU -> world ENU, row-major (9,)
    omega_B: tuple[float, float, float]      # body rates (rad/s, FLU)
    f_B: tuple[float, float, float]          # specific force, what an accelerometer reads (m/s^2, FLU)
    range_m: float = math.inf                # the downward rangefinder (m), inf: nothing in range


def _quat(m00, m01, m02, m10, m11, m12, m20, m21, m22) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of a rotation matrix: Shepperd's method on plain floats, as
    vehicle/frames.py matrix_to_quat does on arrays (a tenth of its cost, 1200 times a second)."""
    tr = m00 + m11 + m22
    if tr > 0:
        r = 2.0 * math.sqrt(1.0 + tr)
        q = (0.25 * r, (m21 - m12) / r, (m02 - m20) / r, (m10 - m01) / r)
    elif m00 > m11 and m00 > m22:
        r = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = ((m21 - m12) / r, 0.25 * r, (m01 + m10) / r, (m02 + m20) / r)
    elif m11 > m22:
        r = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m02 - m20) / r, (m01 + m10) / r, 0.25 * r, (m12 + m21) / r)
    else:
        r = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m10 - m01) / r, (m02 + m20) / r, (m12 + m21) / r, 0.25 * r)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0:
        n = -n
    return q[0] / n, q[1] / n, q[2] / n, q[3] / n


# One state line (printf-style: json.dumps costs a quarter of a frame).  %.9g keeps every float
# ArduPilot reads (single precision) exact.
_LINE = ('\n{"timestamp":%.9g,"imu":{"gyro":[%.9g,%.9g,%.9g],"accel_body":[%.9g,%.9g,%.9g]},'
         '"position":[%.9g,%.9g,%.9g],"velocity":[%.9g,%.9g,%.9g],"quaternion":[%.9g,%.9g,%.9g,%.9g]%s}\n')


def state_line(s: PhysicsState, origin_W) -> bytes:
    """The JSON line ArduPilot reads: NED position from ``origin_W`` (its home), FRD body.

    ENU -> NED swaps x and y and negates z; FLU -> FRD negates y and z; so R_NED_FRD's rows are
    R_WB's rows 1, 0, -2 with columns 1 and 2 negated (vehicle/frames.py has the matrices).
    """
    px, py, pz = s.p_W
    R = s.R_WB
    q = _quat(R[3], -R[4], -R[5], R[0], -R[1], -R[2], -R[6], R[7], R[8])
    wx, wy, wz = s.omega_B
    fx, fy, fz = s.f_B
    vx, vy, vz = s.v_W
    rng = ',"rng_1":%.6g' % s.range_m if math.isfinite(s.range_m) else ""
    return (_LINE % (s.t, wx, -wy, -wz, fx, -fy, -fz, py - origin_W[1], px - origin_W[0], origin_W[2] - pz,
                     vy, vx, -vz, *q, rng)).encode()

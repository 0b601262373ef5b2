"""Typed scenario models.

Every number a user may want to change lives here with its default and its source.  Models are
strict: an unknown key, a wrong type, a number that is not finite or an impossible value fails at
load with the field named.  No field takes infinity for "no limit": where a limit may be switched
off the field is optional and None says so.  Angles are in degrees where the field name says
``_deg``, radians nowhere in configs.
"""

from __future__ import annotations

import enum
import math
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, Strict, model_validator

# Numbers are strict: YAML reads ``true`` as a boolean, which pydantic's lax mode takes for 1
# (``duration_s: true`` ran for one second), and "3" for 3.  An int is still accepted as a float.
Float = Annotated[float, Strict()]
Int = Annotated[int, Strict()]
# Bounds of the arena (m).  Its sides: the tracker's search lanes keep 5 m inside the fence on
# each side (mission/tracker.py, lawnmower), so a 10 m arena leaves them one lane; the renderer's
# far plane is 500 m (world/mjcf.py), so a 300 m square's diagonal (424 m) stays in view.  Its
# height: drones in the open category fly below 120 m (EU 2019/947; the FAA's part 107: 400 ft).
MIN_ARENA_SIDE_M, MAX_ARENA_SIDE_M = 10.0, 300.0
MAX_ARENA_HEIGHT_M = 120.0
ArenaSide = Annotated[Float, Field(ge=MIN_ARENA_SIDE_M, le=MAX_ARENA_SIDE_M)]
# A point of the world (m): no further out on any axis than the largest arena's side, so that
# wherever a pattern or a decoy is drawn around an arena's points, it is still one.
Coordinate = Annotated[Float, Field(ge=-MAX_ARENA_SIDE_M, le=MAX_ARENA_SIDE_M)]
Vec3 = tuple[Coordinate, Coordinate, Coordinate]
Pos = Annotated[Float, Field(gt=0)]
NonNeg = Annotated[Float, Field(ge=0)]
# A calibration error (deg): beyond 10 degrees a mount is not calibrated at all.
SmallAngle = Annotated[Float, Field(ge=-10, le=10)]
Phase = Annotated[Float, Field(ge=0, lt=1)]
# A heading, direction or yaw (deg): a turn either way; more is a typo, not an angle.
Angle = Annotated[Float, Field(ge=-360, le=360)]
# A colour component.
Unit = Annotated[Float, Field(ge=0, le=1)]
# An image side (px): what MuJoCo's offscreen buffer and a camera's sensor both manage.
ImageSide = Annotated[Int, Field(gt=0, le=4096)]
# Longest name: a run's folder adds some 25 characters to a scenario's, and file systems allow 255.
MAX_NAME_LENGTH = 64
# Names of UAVs, cameras, the target and objects: they name MuJoCo bodies, log topics and fly
# config keys.
Identifier = Annotated[str, Field(min_length=1, max_length=MAX_NAME_LENGTH, pattern=r"^[A-Za-z][A-Za-z0-9_]*$")]
# A scenario's name also names its run's folder (runs/<name>-seed<N>-<camera>): letters, digits,
# "_", "-" and ".", first a letter or digit, so that it is one folder's name and never "..".
ScenarioName = Annotated[str, Field(min_length=1, max_length=MAX_NAME_LENGTH,
                                    pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")]
# Largest seed: numpy's and every JSON reader's signed 64-bit integer (it also names run folders).
MAX_SEED = 2**63 - 1


def _ordered(r: tuple[float, float]) -> tuple[float, float]:
    if not r[0] <= r[1]:
        raise ValueError(f"low ({r[0]}) is above high ({r[1]})")
    return r


# A range [low, high] of a drawn condition; a trial draws uniformly within it.
Range = Annotated[tuple[Float, Float], AfterValidator(_ordered)]
NonNegRange = Annotated[tuple[NonNeg, NonNeg], AfterValidator(_ordered)]
AngleRange = Annotated[tuple[Angle, Angle], AfterValidator(_ordered)]


class StrictModel(BaseModel):
    """Base of every config model: unknown keys, non-finite numbers and late changes are refused."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False)


class Role(str, enum.Enum):
    GRABBER = "grabber"
    TRACKER = "tracker"
    IDLE = "idle"


# Bounds of the simulation's rates (Hz) and length (s).
# Physics: MuJoCo's Euler step stays under a third of the fastest thing it integrates (the motors'
# 15-20 ms time constants, also checked against the rate); beyond 5 kHz (0.2 ms steps) nothing
# is resolved better and a two-minute run of three UAVs takes hours.
MIN_PHYSICS_RATE_HZ, MAX_PHYSICS_RATE_HZ = 200.0, 5000.0
# Control: ArduCopter's main loop runs at 50 to 400 Hz (SCHED_LOOP_RATE); the simulated
# autopilot is tuned at 100 Hz and flown at 50 in the tests.  Its upper bound is the physics
# rate, which it divides.
MIN_CONTROL_RATE_HZ = 50.0
# Air (wind, drag, geofence, grab switch): the switch must read closed for grab_confirm_s (0.3 s)
# to count, three readings at 10 Hz.
MIN_AIR_RATE_HZ = 10.0
# Guidance: at least five commands a second, two and a half per 0.5 s of the onboard watchdog
# (mavlink.watchdog_timeout_s) that stops the vehicle between two commands.
MIN_GUIDANCE_RATE_HZ = 5.0
# Cameras: what a USB or CSI camera delivers, 5 to 240 frames a second.
MIN_CAMERA_RATE_HZ, MAX_CAMERA_RATE_HZ = 5.0, 240.0
# An hour: longer than any multirotor's battery lasts (20-30 minutes).
MAX_DURATION_S = 3600.0


class SimConfig(StrictModel):
    """Rates of the simulation loop (DESIGN.md: physics 500 Hz, cameras 30 Hz, guidance 20 Hz)."""

    physics_rate_hz: Annotated[Float, Field(ge=MIN_PHYSICS_RATE_HZ, le=MAX_PHYSICS_RATE_HZ)] = 500.0
    # ArduCopter runs its rate loop at 400 Hz; 100 Hz keeps three UAVs above 100x real time and
    # is still four times faster than the motors' time constant.
    control_rate_hz: Annotated[Float, Field(ge=MIN_CONTROL_RATE_HZ)] = 100.0
    # Wind, drag, geofence and grab-switch updates: turbulence scale lengths give correlation
    # times of seconds, so 25 Hz resolves them and saves most of the cost of doing it at 100 Hz.
    air_rate_hz: Annotated[Float, Field(ge=MIN_AIR_RATE_HZ)] = 25.0
    # Frames are taken at control ticks: at most the control rate (checked below).
    camera_rate_hz: Annotated[Float, Field(ge=MIN_CAMERA_RATE_HZ, le=MAX_CAMERA_RATE_HZ)] = 30.0
    guidance_rate_hz: Annotated[Float, Field(ge=MIN_GUIDANCE_RATE_HZ)] = 20.0
    duration_s: Annotated[Float, Field(gt=0, le=MAX_DURATION_S)] = 120.0

    @model_validator(mode="after")
    def _rates_divide(self) -> "SimConfig":
        ratio = self.physics_rate_hz / self.control_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
            raise ValueError(
                f"control_rate_hz ({self.control_rate_hz}) must divide physics_rate_hz ({self.physics_rate_hz})")
        air = self.control_rate_hz / self.air_rate_hz
        if abs(air - round(air)) > 1e-9 or air < 1:
            raise ValueError(
                f"air_rate_hz ({self.air_rate_hz}) must divide control_rate_hz ({self.control_rate_hz})")
        if self.guidance_rate_hz > self.control_rate_hz:
            raise ValueError("guidance_rate_hz must not exceed control_rate_hz")
        if self.camera_rate_hz > self.control_rate_hz:
            raise ValueError(f"camera_rate_hz ({self.camera_rate_hz}) must not exceed control_rate_hz "
                             f"({self.control_rate_hz}): frames are taken at control ticks")
        return self


class ArenaConfig(StrictModel):
    """Flying area: a box centred on the world origin; leaving it is a geofence breach.
    Defaults follow the MBZIRC 2020 arena (about 100 m x 60 m) and a 20 m ceiling."""

    size_x: ArenaSide = 100.0
    size_y: ArenaSide = 60.0
    height: Annotated[Float, Field(gt=0, le=MAX_ARENA_HEIGHT_M)] = 20.0


# Strongest wind, gust or turbulence level (m/s): MIL-F-8785C's severe turbulence has a W20 of
# 75 kt (39 m/s); no multirotor flies in more.
MAX_WIND_MPS = 40.0
WindSpeed = Annotated[Float, Field(ge=0, le=MAX_WIND_MPS)]


class TurbulenceConfig(StrictModel):
    """Dryden turbulence, MIL-F-8785C low-altitude form (h < 1000 ft)."""

    enabled: bool = True
    # Wind speed at 20 ft (m/s): 15 kt is "light" in MIL-F-8785C; 3.0 m/s mean wind suits a
    # lower value, so the default is the light level scaled to the mean wind at 20 ft.
    w20_mps: WindSpeed = 3.0


class GustConfig(StrictModel):
    """Discrete "1 - cosine" gusts (MIL-F-8785C) arriving as a Poisson process."""

    enabled: bool = True
    amplitude_mps: WindSpeed = 1.5
    duration_s: Pos = 2.0
    mean_interval_s: Pos = 15.0


class WindConfig(StrictModel):
    mean_speed_mps: WindSpeed = 3.0
    # Direction the wind blows towards, ENU azimuth from world x, counter-clockwise.
    direction_deg: Angle = 0.0
    turbulence: TurbulenceConfig = TurbulenceConfig()
    gusts: GustConfig = GustConfig()


# Bounds of a multirotor: the open category's 25 kg (EU 2019/947), and 3 m for any dimension of
# it or of what it carries (an agricultural DJI Agras T40 spans 2.8 m, propellers included).
# Below, a millimetre, a gram and the inertia of a 27 g Crazyflie (1.4e-5 kg m^2) over ten:
# nothing smaller is part of a drone, and MuJoCo refuses a body whose mass or inertia is tiny.
MAX_AIRFRAME_MASS_KG = 25.0
MIN_PART_SIZE_M, MAX_PART_SIZE_M = 1e-3, 3.0
MIN_PART_MASS_KG = 1e-3
MIN_INERTIA_KGM2 = 1e-6
# Racing quadrotors reach a thrust-to-weight of 10-15, and 50 m/s.
MAX_THRUST_TO_WEIGHT = 15.0
MAX_AIRFRAME_SPEED_MPS = 50.0
# Quadratic drag 0.5 rho Cd A (N s^2/m^2) of a 3 m square plate face on (Cd 1.2): 6.6.
MAX_DRAG_COEFFICIENT = 10.0
Drag = Annotated[Float, Field(ge=0, le=MAX_DRAG_COEFFICIENT)]
PartSize = Annotated[Float, Field(ge=MIN_PART_SIZE_M, le=MAX_PART_SIZE_M)]
PartMass = Annotated[Float, Field(ge=MIN_PART_MASS_KG)]
Inertia = Annotated[Float, Field(ge=MIN_INERTIA_KGM2)]
# A camera or the arm's root, from the body's centre (m, each axis): on the airframe.
MountOffset = Annotated[Float, Field(ge=-MAX_PART_SIZE_M, le=MAX_PART_SIZE_M)]


class AirframeConfig(StrictModel):
    """A quadrotor in X configuration.  Defaults: IRIS (PX4 Gazebo model) scaled to the grabber's
    2.2 kg with its arm and a thrust-to-weight of about 2.5 (DESIGN.md, reference parameters)."""

    mass_kg: Annotated[Float, Field(ge=MIN_PART_MASS_KG, le=MAX_AIRFRAME_MASS_KG)] = 2.2
    # Principal moments (kg m^2); a rigid body's obey the triangle inequality (checked below).
    inertia_kgm2: tuple[Inertia, Inertia, Inertia] = (0.0427, 0.0427, 0.081)
    arm_length_m: PartSize = 0.25
    prop_radius_m: PartSize = 0.128
    body_size_m: tuple[PartSize, PartSize, PartSize] = (0.47, 0.47, 0.11)
    thrust_to_weight: Annotated[Float, Field(gt=1.0, le=MAX_THRUST_TO_WEIGHT)] = 2.5
    motor_time_constant_s: Pos = 0.02
    # Rotor yaw moment per newton of thrust (m), IRIS "momentConstant".
    moment_constant_m: Pos = 0.06
    # Quadratic body drag 0.5 rho Cd A, per axis of the body frame (N s^2 / m^2).
    drag_coefficient: tuple[Drag, Drag, Drag] = (0.035, 0.035, 0.07)
    # Fastest horizontal speed the airframe can physically fly (m/s).
    max_speed_mps: Annotated[Float, Field(gt=0, le=MAX_AIRFRAME_SPEED_MPS)] = 16.0
    color_rgba: tuple[Unit, Unit, Unit, Unit] = (0.2, 0.2, 0.25, 1.0)

    @model_validator(mode="after")
    def _rigid_inertia(self) -> "AirframeConfig":
        # MuJoCo refuses a body whose moments break it ("inertia must satisfy A + B >= C").
        a, b, c = self.inertia_kgm2
        if a + b < c or b + c < a or a + c < b:
            raise ValueError(f"inertia_kgm2 {self.inertia_kgm2}: no rigid body has these moments "
                             "(each must be at most the sum of the other two)")
        return self


class AutopilotConfig(StrictModel):
    """Cascaded controller that behaves like ArduCopter in GUIDED mode.  Gains from ArduPilot's
    AC_PosControl defaults where they exist (PSC_*); attitude and rate loops tuned for the airframe."""

    pos_xy_p: Pos = 1.0
    vel_xy_p: Pos = 2.0
    vel_xy_i: NonNeg = 1.0
    vel_xy_d: NonNeg = 0.5
    vel_xy_imax_mps2: NonNeg = 2.0
    pos_z_p: Pos = 1.0
    vel_z_p: Pos = 5.0
    vel_z_i: NonNeg = 2.0
    accel_xy_max_mps2: Pos = 4.0
    # ArduCopter PSC_JERK_XY default.
    jerk_xy_max_mps3: Pos = 5.0
    accel_z_max_mps2: Pos = 4.0
    # Attitude P (1/s): body-rate demand per radian of attitude error; ArduCopter's
    # ATC_ANG_RLL_P / ATC_ANG_PIT_P default.  A stiffer 8 drove the grabber, arm out and
    # yawing, into a torque-saturated pitch limit cycle that grew until it tumbled.
    angle_p: Pos = 4.5
    yaw_p: Pos = 3.0
    # Rate loop in angular acceleration per rate error (1/s) and per rate-error derivative (-);
    # the torque is the inertia times that, so one tuning fits airframes of any size.
    rate_rp_p: Pos = 25.0
    rate_rp_d: NonNeg = 0.05
    rate_rp_i: NonNeg = 40.0
    # Limit of the rate integrator (rad/s^2 of angular acceleration).
    rate_rp_imax: NonNeg = 200.0
    rate_yaw_p: Pos = 15.0
    # Share of a rotor's thrust range yaw keeps even when roll and pitch need it all
    # (ArduCopter MOT_YAW_HEADROOM, default 200 of 1000).
    yaw_headroom: Annotated[Float, Field(ge=0, le=0.5)] = 0.2
    # How far towards hover the mixer may raise a low collective to keep attitude authority:
    # in a calm descent and otherwise (ArduCopter ATC_THR_MIX_MIN and ATC_THR_MIX_MAX defaults).
    throttle_mix_min: Annotated[Float, Field(ge=0, le=1)] = 0.1
    throttle_mix_max: Annotated[Float, Field(ge=0, le=1)] = 0.5
    # Share of the rotors' torque the attitude loop may use for angular acceleration.
    attitude_accel_share: Annotated[Float, Field(gt=0, le=1)] = 0.5
    # Yaw-rate commands are shaped with this angular acceleration (ArduCopter ATC_ACCEL_Y_MAX).
    yaw_accel_max_deg_s2: Pos = 270.0
    max_speed_xy_mps: Pos = 12.0
    max_speed_z_mps: Pos = 3.0
    max_tilt_deg: Annotated[Float, Field(gt=0, lt=80)] = 35.0
    max_yaw_rate_deg_s: Pos = 90.0
    # GUIDED stops the vehicle if no set-point arrives for this long (ArduCopter: 3 s).
    setpoint_timeout_s: Pos = 3.0
    land_speed_mps: Pos = 0.5
    # GUIDED's take-off climbs at WPNAV_SPEED_UP (ArduCopter's default 250 cm/s, AC_WPNav.cpp
    # WPNAV_WP_SPEED_UP_CMS; docs/flying.md keeps it); 1.5 m/s before made the tracker's climb to
    # its search altitude 4 s longer than ArduCopter's.
    takeoff_speed_mps: Pos = 2.5


class EstimatorPreset(str, enum.Enum):
    """Quality of a vehicle's own-state estimate (see :class:`EstimatorErrorConfig`)."""

    IDEAL = "ideal"
    RTK = "rtk"
    GNSS = "gnss"
    DEGRADED = "degraded"


class EstimatorErrorParams(StrictModel):
    """Error processes of an autopilot's state estimate, all set: Gauss-Markov processes
    (``sigma``: stationary standard deviation per axis, ``tau``: the time its autocorrelation
    takes to fall to 1/e), the position, velocity and attitude ones seen through the EKF's
    output lag ``output_tau_s``, and the gyro's white noise.  Position and velocity errors are in the world frame, the attitude
    error is a small rotation in the world frame (tilt about x and y, heading about z), the gyro
    errors are in the body frame (:mod:`aircatch.sensors.estimator_errors`)."""

    horizontal_sigma_m: NonNeg
    horizontal_tau_s: Pos
    vertical_sigma_m: NonNeg
    vertical_tau_s: Pos
    velocity_sigma_mps: NonNeg
    velocity_tau_s: Pos
    roll_pitch_sigma_deg: NonNeg
    roll_pitch_tau_s: Pos
    yaw_sigma_deg: NonNeg
    yaw_tau_s: Pos
    # White gyro noise as a density (deg/s per sqrt(Hz)): its sample at the control period dt has
    # the standard deviation density / sqrt(dt).
    gyro_noise_deg_s_rthz: NonNeg
    gyro_bias_sigma_deg_s: NonNeg
    gyro_bias_tau_s: Pos
    # The EKF's output is smoothed: its output predictor pulls the reported state towards the
    # filter's with this time constant (ArduPilot EKF3: EK3_TAU_OUTPUT, default 25 cs), so the
    # reported position, velocity and attitude errors change smoothly rather than jump at every
    # tick.  The sigmas and correlation times above are those of the smoothed errors.
    output_tau_s: Pos = 0.25
    # Between fixes the EKF's position is the integral of its velocity, so the velocity error
    # carries the position off until the fixes pull it back with this time constant (s): the
    # slow pole of the EKF's steady-state position/velocity gain at the preset's fix noise.  The
    # position errors above are the fixes' own wander; this drift adds to them.
    position_pull_tau_s: Pos

    def any_error(self) -> bool:
        """Whether any error has a size above zero."""
        return any(getattr(self, k) > 0 for k in _ERROR_SIZES)

    @model_validator(mode="after")
    def _slower_than_the_output(self) -> "EstimatorErrorParams":
        for k in ("horizontal_tau_s", "vertical_tau_s", "velocity_tau_s", "roll_pitch_tau_s", "yaw_tau_s"):
            if getattr(self, k) <= self.output_tau_s:
                raise ValueError(f"{k} ({getattr(self, k)}) must be longer than output_tau_s "
                                 f"({self.output_tau_s}): a smoothed error cannot decorrelate faster")
        return self


# The fields that size an error; the others are time scales.
_ERROR_SIZES = tuple(k for k in EstimatorErrorParams.model_fields if "sigma" in k or "noise" in k)


# Sources, cited by the short names below:
#  EKF3:  ArduPilot AP_NavEKF3.cpp copter defaults: EK3_POSNE_M_NSE 0.5 m, EK3_VELNE_M_NSE 0.3 m/s,
#         EK3_ACC_P_NSE 0.35 m/s^2; height from the barometer (EK3_SRC1_POSZ = 1) unless a
#         high-quality receiver (u-blox F9P) is set as its source (ArduPilot "EKF Source Selection").
#  SITL:  ArduPilot SITL adds no GNSS or gyro noise by default (SIM_GPS_NOISE 0, SIM_GPS_VERR 0,
#         SIM_GYR1_RND 0) and reports SIM_GPS_ACC 0.3 m at SIM_GPS_HZ 5.
#  PX4G:  PX4-SITL_gazebo gazebo_gps_plugin: GNSS error correlation time 60 s; its vertical
#         random walk (4.0) twice the horizontal (2.0).
#  PX4I:  PX4-SITL_gazebo gazebo_imu_plugin (ADIS16448): gyro noise density 3.39e-4 rad/s/sqrt(Hz)
#         (0.0194 deg/s/sqrt(Hz)); bias random walk 3.88e-5 rad/s^2/sqrt(Hz) with a 1000 s
#         correlation time, a stationary in-run bias of 3.88e-5 sqrt(1000 / 2) = 8.7e-4 rad/s
#         (0.05 deg/s).  Its 0.5 deg/s turn-on bias is not modelled: ArduPilot calibrates the
#         gyros at boot.
#  XS:    Xsens MTi-G-700 GPS/INS (MTi User Manual MT0605P, 4.3-4.4): roll/pitch 0.2 deg static,
#         0.3 deg dynamic (1.0 deg max), yaw 1.0 deg; velocity 0.1 m/s; position 1.0 m horizontal,
#         2.0 m vertical.
#  UBX:   u-blox datasheets: M8N 2.5 m CEP and M9N 1.5 m CEP standalone, 0.05 m/s velocity;
#         ZED-F9P RTK 0.01 m + 1 ppm CEP (0.0085 m per axis).
#  PULL:  the slow pole of the steady-state Kalman filter of a position/velocity state driven by
#         EK3_ACC_P_NSE (0.35 m/s^2) and fused with 5 Hz fixes of EK3_VELNE_M_NSE (0.3 m/s) velocity
#         noise and the preset's position noise (EKF3's lower limit 0.1 m, 0.5 m, 1.5 m); the
#         position's 1/e time after a velocity error has carried it off.
#  USFS:  a calibrated MEMS magnetometer heading has about 2 deg RMS of residual error (Tlera
#         USFS / EM7180 notes); an autopilot's compass near its motors does no better.
# Where a number has no published figure it says "estimate" and why.
ESTIMATOR_PRESETS: dict[EstimatorPreset, EstimatorErrorParams] = {
    EstimatorPreset.RTK: EstimatorErrorParams(
        # UBX F9P's 0.0085 m per axis, rounded up: the EKF weights a fix as at least 0.1 m
        # (EK3_POSNE_M_NSE's lower limit) and fills in 5 Hz fixes from the IMU.
        horizontal_sigma_m=0.02,
        horizontal_tau_s=60.0,  # PX4G
        vertical_sigma_m=0.04,  # twice the horizontal, as GNSS height (PX4G, XS), the EKF's source
        vertical_tau_s=60.0,  # PX4G
        # Estimate: the receiver's 0.05 m/s (UBX) smoothed by the EKF's ~0.4 s velocity time
        # constant (sqrt(EK3_VELNE_M_NSE^2 x 0.2 s) / EK3_ACC_P_NSE) and held by cm positions.
        velocity_sigma_mps=0.03,
        # Estimate: that 0.4 s time constant plus the receiver's own smoothing.
        velocity_tau_s=1.0,
        roll_pitch_sigma_deg=0.2,  # XS static
        # Estimate: tilt is pulled back by gravity and GNSS velocity within seconds.
        roll_pitch_tau_s=10.0,
        yaw_sigma_deg=1.0,  # XS
        # Estimate: compass interference changes with heading and place over tens of seconds.
        yaw_tau_s=60.0,
        gyro_noise_deg_s_rthz=0.0194,  # PX4I
        gyro_bias_sigma_deg_s=0.05,  # PX4I in-run bias
        gyro_bias_tau_s=1000.0,  # PX4I
        position_pull_tau_s=0.42),  # PULL, with 0.1 m fixes
    EstimatorPreset.GNSS: EstimatorErrorParams(
        horizontal_sigma_m=0.5,  # EKF3 EK3_POSNE_M_NSE: the fix noise EKF3 is tuned for (SITL reports 0.3)
        horizontal_tau_s=60.0,  # PX4G
        # Estimate: the EKF's height is the barometer's (EKF3), which wanders less than GNSS height
        # (twice the horizontal: PX4G, XS); taken equal to the horizontal.
        vertical_sigma_m=0.5,
        vertical_tau_s=60.0,  # PX4G
        velocity_sigma_mps=0.1,  # XS; twice UBX M8N's 0.05 m/s once the EKF's IMU errors join in
        velocity_tau_s=1.0,  # estimate, as for rtk
        roll_pitch_sigma_deg=0.3,  # XS dynamic
        roll_pitch_tau_s=10.0,  # estimate, as for rtk
        yaw_sigma_deg=2.0,  # USFS
        yaw_tau_s=60.0,  # estimate, as for rtk
        gyro_noise_deg_s_rthz=0.0194,  # PX4I
        gyro_bias_sigma_deg_s=0.05,  # PX4I in-run bias
        gyro_bias_tau_s=1000.0,  # PX4I
        position_pull_tau_s=1.6),  # PULL, with 0.5 m fixes
    # Three times gnss throughout (estimate: few satellites or multipath, a disturbed compass,
    # vibration): 1.5 m per axis is 1.8 m CEP, between UBX M9N's 1.5 m and M8N's 2.5 m standalone;
    # 0.3 m/s is the GNSS velocity noise EKF3 assumes (EK3_VELNE_M_NSE); 0.9 deg tilt is near
    # XS's 1.0 deg maximum.
    EstimatorPreset.DEGRADED: EstimatorErrorParams(
        horizontal_sigma_m=1.5, horizontal_tau_s=60.0, vertical_sigma_m=1.5, vertical_tau_s=60.0,
        velocity_sigma_mps=0.3, velocity_tau_s=1.0, roll_pitch_sigma_deg=0.9, roll_pitch_tau_s=10.0,
        yaw_sigma_deg=6.0, yaw_tau_s=60.0, gyro_noise_deg_s_rthz=0.058, gyro_bias_sigma_deg_s=0.15,
        gyro_bias_tau_s=1000.0, position_pull_tau_s=4.9),  # PULL, with 1.5 m fixes
}
# Ideal: the estimate is the truth, as in ArduPilot SITL's defaults (SITL).  Its correlation times
# are gnss's, so that an override of a sigma alone gives a process of a sensible time scale.
ESTIMATOR_PRESETS[EstimatorPreset.IDEAL] = ESTIMATOR_PRESETS[EstimatorPreset.GNSS].model_copy(
    update=dict.fromkeys(_ERROR_SIZES, 0.0))

_OptNonNeg = Annotated[Float, Field(ge=0)] | None
_OptPos = Annotated[Float, Field(gt=0)] | None


class EstimatorErrorConfig(StrictModel):
    """How far the own-state estimate is from the truth: a preset, and any of its numbers
    overridden.  In a scenario, ``estimator: gnss`` or ``estimator: {preset: gnss,
    velocity_sigma_mps: 0.1}``.  A field left out (None) takes the preset's value; the fields and
    their units are those of :class:`EstimatorErrorParams`, the presets' values and sources are in
    ``ESTIMATOR_PRESETS``.  ``ideal`` (the default) has no errors at all."""

    preset: EstimatorPreset = EstimatorPreset.IDEAL
    horizontal_sigma_m: _OptNonNeg = None
    horizontal_tau_s: _OptPos = None
    vertical_sigma_m: _OptNonNeg = None
    vertical_tau_s: _OptPos = None
    velocity_sigma_mps: _OptNonNeg = None
    velocity_tau_s: _OptPos = None
    roll_pitch_sigma_deg: _OptNonNeg = None
    roll_pitch_tau_s: _OptPos = None
    yaw_sigma_deg: _OptNonNeg = None
    yaw_tau_s: _OptPos = None
    gyro_noise_deg_s_rthz: _OptNonNeg = None
    gyro_bias_sigma_deg_s: _OptNonNeg = None
    gyro_bias_tau_s: _OptPos = None
    output_tau_s: _OptPos = None

    @model_validator(mode="before")
    @classmethod
    def _preset_name(cls, data: object) -> object:
        # A bare preset name stands for that preset without overrides.
        return {"preset": data} if isinstance(data, str) else data

    @model_validator(mode="after")
    def _resolvable(self) -> "EstimatorErrorConfig":
        self.resolve()  # overrides that no process could have fail at load
        return self

    def resolve(self) -> EstimatorErrorParams:
        """The preset's parameters with this config's overrides applied (validated)."""
        overrides = self.model_dump(exclude={"preset"}, exclude_none=True)
        return EstimatorErrorParams.model_validate({**ESTIMATOR_PRESETS[self.preset].model_dump(), **overrides})


class WindEstimateConfig(StrictModel):
    """The autopilot's wind estimate (ArduPilot EKF3's drag fusion on a multirotor,
    :mod:`aircatch.sensors.wind_estimate`).  ``enabled: false`` is an autopilot without a drag model:
    it reports no wind."""

    enabled: bool = True
    # The EKF's wind states follow the air over about this long (s): estimate, from their slow
    # process noise (EK3_WIND_P_NSE), which also averages out turbulence.
    response_s: Pos = 5.0
    # Standard deviation of the drag model's scale error, drawn per trial: EK3_DRAG_BCOEF_X/Y come
    # from the vehicle's mass and areas measured on photographs (ArduPilot's "Windspeed Estimation
    # and Baro Compensation"); estimate: to about 10 %.
    drag_scale_sigma: Annotated[Float, Field(ge=0.0, le=0.5)] = 0.1


class SensorNoiseConfig(StrictModel):
    """Errors of the own-state report (an EKF output, not raw sensors) and the lidar's noise.

    ``estimator`` sets the estimate's errors as processes in time (a preset such as ``gnss``).
    The four standard deviations below are white noise, drawn afresh every control tick and added
    on top of those errors (attitude as a small rotation in the body frame)."""

    estimator: EstimatorErrorConfig = EstimatorErrorConfig()
    wind_estimate: WindEstimateConfig = WindEstimateConfig()
    position_m: NonNeg = 0.0
    velocity_mps: NonNeg = 0.0
    attitude_rad: NonNeg = 0.0
    rate_rad_s: NonNeg = 0.0
    # LightWare LW20/C: 1 cm resolution, 0.2-100 m.
    lidar_m: NonNeg = 0.01
    lidar_min_m: NonNeg = 0.2
    lidar_max_m: Pos = 100.0


class CameraMount(str, enum.Enum):
    BODY = "body"
    END_EFFECTOR = "end_effector"


# A camera's field of view across the image (deg): from a telephoto lens's degree to a fisheye's
# 170; a pinhole's image ends before 180.
MIN_FOV_DEG, MAX_FOV_DEG = 1.0, 170.0


class IntrinsicsConfig(StrictModel):
    """A camera's pinhole intrinsics (px): image size, focal lengths and principal point, as
    OpenCV's camera matrix has them.  A focal length that gives no camera's field of view, or a
    principal point off the image, is refused (an infinite fx would blind the camera silently)."""

    width: ImageSide
    height: ImageSide
    fx: Pos
    fy: Pos
    cx: Float
    cy: Float

    @model_validator(mode="after")
    def _a_camera(self) -> "IntrinsicsConfig":
        for name, f, side in (("fx", self.fx, self.width), ("fy", self.fy, self.height)):
            fov = math.degrees(2.0 * math.atan(side / (2.0 * f)))
            if not MIN_FOV_DEG <= fov <= MAX_FOV_DEG:
                raise ValueError(f"{name} ({f} px) gives a field of view of {fov:.3g} deg across {side} px; "
                                 f"a camera's is {MIN_FOV_DEG:g}-{MAX_FOV_DEG:g} deg")
        if not (0.0 <= self.cx <= self.width and 0.0 <= self.cy <= self.height):
            raise ValueError(f"the principal point (cx {self.cx}, cy {self.cy}) is off the "
                             f"{self.width}x{self.height} image")
        return self


class CameraConfig(StrictModel):
    """A Logitech C920 at 640x480: fy about 605 px (43.3 deg vertical field of view), 30 Hz."""

    name: Identifier
    mount: CameraMount = CameraMount.BODY
    # Position of the camera in its mount frame (m, FLU); optical axis along mount x, tilted up
    # by pitch_up_deg.
    position_m: tuple[MountOffset, MountOffset, MountOffset] = (0.15, 0.0, 0.0)
    pitch_up_deg: Annotated[Float, Field(ge=-90, le=90)] = 0.0
    width: ImageSide = 640
    height: ImageSide = 480
    fovy_deg: Annotated[Float, Field(ge=MIN_FOV_DEG, le=MAX_FOV_DEG)] = 43.3
    # Exposure to detection (s): the frame reaches perception this much after it was taken,
    # stamped with its exposure time.  The onboard runner's default for a USB camera.
    latency_s: Annotated[Float, Field(ge=0, le=1.0)] = 0.06
    # How far the onboard calibration's camera axes are turned from the true ones (deg, roll,
    # pitch, yaw about the body axes); campaigns draw it per trial (randomize.mount_error_deg).
    calibration_error_deg: tuple[SmallAngle, SmallAngle, SmallAngle] = (0.0, 0.0, 0.0)


class ManipulatorConfig(StrictModel):
    """Rack-and-pinion arm along body x ending in a ring with forward claws and a basket."""

    # Arm root in the body frame (m, FLU): below the body so the ring clears the propellers.
    mount_m: tuple[MountOffset, MountOffset, MountOffset] = (0.2, 0.0, -0.12)
    retracted_length_m: PartSize = 0.35
    stroke_m: PartSize = 0.45
    speed_mps: Pos = 0.3
    ring_inner_radius_m: PartSize = 0.16
    ring_tube_radius_m: PartSize = 0.01
    claw_length_m: PartSize = 0.12
    claw_count: Annotated[Int, Field(ge=3, le=16)] = 6
    # Half-angle of the slot along the top of the ring and basket for the rod (deg); the
    # slot (2 R sin of it, 13 cm by default) must stay narrower than the ball.
    slot_half_angle_deg: Annotated[Float, Field(gt=0, lt=60)] = 22.5
    basket_depth_m: PartSize = 0.3
    # Axis of the basket pitched down towards its base so a caught ball rolls in, not out.
    basket_tilt_deg: Annotated[Float, Field(ge=0, le=45)] = 12.0
    # Part of the airframe's mass_kg (checked with the UAV).
    mass_kg: PartMass = 0.3
    # The proximity switches in the base close when the ball's surface is this close to the base.
    switch_gap_m: Pos = 0.03


class GuidanceConfig(StrictModel):
    """Gains and limits of the image-based guidance, eqs. 1-3 of the paper.  The paper gives no
    values ("gains selected based on the dynamics"); these were tuned in this simulator."""

    # Eq. 1: yaw rate (rad/s) per pixel of horizontal error, and per pixel/s of its rate.
    kp_psi: NonNeg = 0.004
    kd_psi: NonNeg = 0.0008
    # Eq. 2: climb rate (m/s) per pixel of vertical error, and per pixel/s.
    kp_z: NonNeg = 0.006
    kd_z: NonNeg = 0.001
    # Eq. 3: forward speed (m/s) per metre of range error, and per m/s of range rate.
    kp_r: NonNeg = 0.6
    kd_r: NonNeg = 0.3
    # Range to hold (m) when only tracking.
    range_setpoint_m: NonNeg = 4.0
    max_yaw_rate_deg_s: Pos = 45.0
    max_climb_mps: Pos = 1.5
    max_forward_mps: Pos = 3.0
    max_backward_mps: Pos = 1.5
    # Fastest horizontal speed any guidance command asks for (m/s).  Eq. 3's limits above act
    # on the motion relative to the ball; a moving ball adds its own velocity (fed forward), and
    # a grabber closing at 1.4 m/s on a 2 m/s ball from behind flies 3.4 m/s.
    max_speed_mps: Pos = 5.0
    # No guidance command may take the vehicle below this height (m, lidar): descent is cut
    # and turned into a climb under it.
    min_altitude_m: Pos = 2.0


class GrabberMissionConfig(StrictModel):
    """The grabber's mission (the paper's section 2.6 and Fig. 9): fly to the reported ball,
    search, track the ball with eqs. 1-3, extend the arm, drive the ring through the ball."""

    takeoff_altitude_m: Pos = 6.0
    # With a tracker in the scenario, the grabber climbs at once and waits for its report in
    # the air: its climb (6 s) then overlaps the tracker's (8 s to 12 m) and its search rather
    # than following them, a quarter of the median collaborative capture.  False keeps it on
    # the ground until the report (a field that saves the grabber's battery for the chase).
    wait_in_air: bool = True
    # Where the operator expects the ball (m, world) before any report: the paper's single-UAV
    # experiments start with the target in a known area.  None: wait for a report (a tracker
    # in the scenario) or search on the spot.
    initial_guess_m: Vec3 | None = None
    # Stand-off behind the ball while tracking with the body camera (m): eq. 3's r_des.
    track_range_m: Pos = 3.5
    # The transit flies on (position set-points at the autopilot's speed, the world estimate
    # now of our own sightings) while the body camera sees the ball further than this (m), and
    # hands over to tracking inside it.  Handed over at first sight, 20 m out, eq. 3 closed
    # at 1-2 m/s (its gain and max_forward_mps) where the transit flies 5 m/s.
    transit_handover_m: Pos = 8.0
    # A ball seen closer than this to the body camera while tracking (m) is coming in faster
    # than the stand-off's range loop backs away (a target turning round at its line's end):
    # the grabber backs off before it reaches the arm or the propellers.
    track_min_range_m: Pos = 2.0
    # Against a ball moving faster than path_min_speed_mps the stand-off circles onto the ball's
    # line of motion, ahead of it or in its wake (guidance/path_alignment.py): sideways at
    # path_gain (1/s) times the arc to go, at most path_max_mps; the run-in waits until the
    # line of sight is within path_tolerance_deg of the ball's course.  Under that speed the
    # course is noise and the grabber stays where it arrived.
    path_min_speed_mps: Pos = 0.4
    path_gain: Pos = 0.6
    path_max_mps: Pos = 1.5
    path_tolerance_deg: Annotated[Float, Field(gt=0.0, le=90.0)] = 15.0
    # Lining up does not circle: a ball whose course turns more than path_realign_deg off the
    # line of sight (it was too slow for its course to count when lining up began, or it came
    # out of a turn-round on another line) crosses the ring's line at its own speed, and the
    # grabber goes back to tracking to circle onto it.
    path_realign_deg: Annotated[Float, Field(gt=0.0, le=90.0)] = 30.0
    # In wind the stand-off keeps the rod's lean inside the slot along the ring's top
    # (guidance/path_alignment.py).  The rod leans lean_ref_deg in air moving past the ball at
    # lean_ref_airspeed_mps (ours at 6 m/s: the 60 g ball's and the 50 g rod's drag, Cd 0.47 and
    # 1.1, against their weights; tan(lean) grows with the speed squared); seen along the basket's
    # axis it must stay lean_margin_deg inside the slot's half-angle, for its swing in gusts.
    lean_ref_airspeed_mps: Pos = 6.0
    lean_ref_deg: Annotated[Float, Field(ge=0.0, lt=90.0)] = 30.0
    lean_margin_deg: Annotated[Float, Field(ge=0.0, lt=60.0)] = 10.0
    # Relative speed at which the ring goes through the ball (m/s): fast enough that the
    # impact pulls the ball off its attachment, slow enough that the basket keeps it.
    closing_speed_mps: Pos = 1.4
    # The run-in reaches the closing speed over this time (s).
    closing_ramp_s: Pos = 0.8
    # A run-in starts only while the ball recedes along it slower than this (m/s).  A ball
    # flying away from the ring turns round at its line's end unannounced, and the ring, on a
    # fed-forward velocity half a second behind the turn plus the vehicle's own lag, meets it
    # at twice the closing speed and knocks it off; a ball coming our way only slows into
    # the ring when it turns.  From the wake the grabber holds the line and goes in once the
    # ball has turned round and is coming back.
    max_receding_mps: NonNeg = 0.3
    # Unless the ball flies along a line whose end ahead is known (where it turned round
    # before, perception/line_course.py) and that it will not reach for this long (s) at its
    # speed: the run-in's 2-3 s, and the slowing before the end (v / 2a: a second from 2 m/s
    # at the pattern's 1 m/s^2), with a second to spare.
    receding_turn_clear_s: Pos = 4.5
    # A ball coming our way or crossing is not met this long (s) before the end ahead either,
    # where that end is known: it slows into its turn across the run-in line as well as along
    # it, and the ring on a lagging fed-forward velocity drifts off the line (``moving`` trials
    # 9, 95), or it stops at the basket's mouth and draws back out (151).  Its run-in is
    # shorter: about 2 s from align_range_m at the closing speed, a second of slowing from
    # 2 m/s, and half a second to spare.
    turn_clear_s: Pos = 3.5
    # Nor while the ball's fast and slow velocities (terminal_velocity_filter_s and
    # ball_velocity_filter_s) differ by more than this (m/s): the ball is speeding up or
    # slowing down (out of or into a turn-round), and the run-in's fed-forward velocity lags
    # it; the ring drifts off the line and meets the ball on a claw.
    steady_ball_mps: Pos = 0.3
    # Gain of the correction across the basket's axis in the terminal phase (1/s): the rate at
    # which the ring closes on the ball's line, up and sideways alike.
    align_gain: Pos = 1.5
    # The heading turns the basket towards the ball at this rate (rad/s per rad of bearing
    # error: eq. 1 in bearing form).  Turning about the centre of mass swings the run-in line
    # sideways at the ball by the bearing error times the ball's distance, so the heading alone
    # closes the sideways offset at this rate, and the sideways correction adds only the rest of
    # align_gain.  Both at full gain, the sideways loop closed at 2.5/s through the autopilot's
    # velocity response and swung the ring 0.5-0.8 m either side of the ball every 3 s in gusts
    # (collaborative_windy trial 9: 97 s lining up, a time-out).
    align_heading_gain: Pos = 1.0
    # Before the run-in, the ring is held this far (m) behind the ball along its axis until it
    # is lined up within the tolerance (m) for the settle time (s).  A looser tolerance starts
    # sooner and misses more: at 10 cm, collaborative trials 0-99 caught 95 against 91 (fewer
    # time-outs) but moving 187 of 200 against 194 (11 misses in the terminal phase against 3).
    align_range_m: Pos = 2.5
    align_tolerance_m: Pos = 0.06
    align_settle_s: Pos = 0.5
    # Closer than this (m) while lining up, the ball is coming in before the ring is on its
    # line (a target turning round at its line's end outruns the stand-off's range loop): the
    # grabber backs off rather than meet it off the line.
    align_min_range_m: Pos = 1.2
    # A run-in on which the ball lies further than this (m) off the line is abandoned: the
    # correction across the line (align_gain) cannot bring it into the ring (7 cm between ball
    # and rim) in the second left, and flown on, the ring meets it on a claw or the propellers
    # meet it (collaborative_windy trial 47: 0.45 m off as the target turned round).
    approach_abort_across_m: Pos = 0.25
    # Time constant of the low-pass on the ball velocity fed forward (s) ...
    ball_velocity_filter_s: Pos = 1.0
    # ... and in the terminal phase (s), where the end-effector camera sees the ball from a
    # few metres and our own velocity error, which it carries, must reach the command in time.
    terminal_velocity_filter_s: Pos = 0.3
    # Speed of the gentle braking once the ball is in the basket (m/s^2).
    egress_decel_mps2: Pos = 0.5
    # True: after the egress the grabber flies back over its take-off spot, level, at this speed
    # (m/s) and the egress's braking, for at most this long (s), and lands there, where a landing
    # where it stops can bring its legs down on a roof's edge the downward rangefinder has not
    # seen (collaborative_decoys, 4 of 200).  Off by default: at the egress height it crosses
    # the target's track under the rod, which struck a propeller on the way (moving trial 50),
    # and three balls of 200 fell out of the basket on the way.
    land_at_home: bool = False
    return_speed_mps: Pos = 1.5
    return_timeout_s: Pos = 60.0
    # From the moment the grab switch first closes, and from the start of a back-off, the
    # grabber sinks at this speed (m/s) for this long (s): the rod then stands in the basket's
    # slot (or, the ball knocked off, swings free) at the height of the propellers, a metre ahead
    # of them, and a grabber flying on level would run it into them.
    egress_sink_mps: Pos = 0.8
    egress_sink_s: Pos = 1.2
    # The grab switch must be closed this long (s) within the window after it first closes (s)
    # to count: a debounce that a ball rolling to rest in the basket does not defeat.
    grab_confirm_s: Pos = 0.3
    grab_window_s: Pos = 1.5
    # Once the end-effector camera has lost the ball close in, the switch must close within
    # this long (s) after the ball was due at it (from its last range and the closing speed):
    # the range's error at under a metre and the ball's settling into the basket take less.
    miss_margin_s: Pos = 0.35
    max_attempts: Annotated[Int, Field(ge=1, le=20)] = 4
    # Mission seconds from the grabber's first tick until it gives up.
    time_limit_s: Pos = 150.0
    # Closest our UAV may come to the target drone's body and propellers, surface to surface (m).
    min_clearance_m: Pos = 0.6
    # Distance to back off to after a miss (m).
    backoff_range_m: Pos = 4.0
    # Local search when nothing is in view: yaw rate (deg/s) and time before widening (s).
    search_yaw_rate_deg_s: Pos = 30.0
    # A report older than this is not guided on (s) ...
    stale_report_s: Pos = 3.0
    # ... but one up to this old is still flown towards (s).
    transit_memory_s: Pos = 20.0
    # The ball may be out of the tracking camera's view this long before the track is given up.
    lost_timeout_s: Pos = 2.5
    # Lining up, the ball unseen by both cameras for longer than this (s) is backed off from:
    # it may have turned round towards the ring.  Brief losses (a pitch that takes it out of
    # the end-effector camera's frame) last a quarter to a third of a second.
    align_blind_s: Pos = 0.6

    @model_validator(mode="after")
    def _check_align_ranges(self) -> "GrabberMissionConfig":
        if self.track_min_range_m >= self.track_range_m:
            raise ValueError(f"track_min_range_m ({self.track_min_range_m}) must be below track_range_m "
                             f"({self.track_range_m}): the ball is held at the one and backed off from inside the other")
        if self.path_realign_deg < self.path_tolerance_deg:
            raise ValueError(f"path_realign_deg ({self.path_realign_deg}) must not be below path_tolerance_deg "
                             f"({self.path_tolerance_deg}): lining up would start and stop on the same course")
        if self.align_min_range_m >= self.align_range_m:
            raise ValueError(f"align_min_range_m ({self.align_min_range_m}) must be below align_range_m "
                             f"({self.align_range_m}): the ring is held at the one and backs off inside the other")
        if self.align_heading_gain > self.align_gain:
            raise ValueError(f"align_heading_gain ({self.align_heading_gain}) must not exceed align_gain "
                             f"({self.align_gain}): the heading alone would close the ring sideways faster "
                             "than it closes up and down")
        if self.approach_abort_across_m <= self.align_tolerance_m:
            raise ValueError(f"approach_abort_across_m ({self.approach_abort_across_m}) must be above "
                             f"align_tolerance_m ({self.align_tolerance_m}): a run-in would be abandoned as it starts")
        return self


# Physics steps that a motor's first-order lag must span at least (Scenario._check_motors_resolved).
_STEPS_PER_MOTOR_LAG = 3
# The autopilot's proportional gains (1/s) of its first-order loops, each times the control period
# below this (Scenario._check_gains_resolved): a discrete loop k x = -x dt overshoots in one step
# from k dt = 1 and diverges from 2.
_AUTOPILOT_P_GAINS = ("pos_xy_p", "vel_xy_p", "pos_z_p", "vel_z_p", "angle_p", "yaw_p", "rate_rp_p", "rate_yaw_p")
_MAX_GAIN_TIMES_PERIOD = 1.0

# Height of a tracker's search above the target drone's highest (m): the two airframes' half
# spans (0.64 m) plus two GNSS height errors of each (0.5 m sigma, gnss preset).
_SEARCH_ABOVE_TARGET_M = 2.0
# Margin (deg) a tracker's aim keeps inside its camera's vertical field of view: the pitch of a
# multirotor braking at 0.18 g (atan 0.18 = 10 deg), which swings a body camera's view by as
# much.  Collaborative trials lost the ball out of the bottom of the image when a level camera's
# aim sat 1.2 deg from its edge.
_TRACKER_AIM_MARGIN_DEG = 10.0


# Narrowest lanes of the tracker's search (m): its camera sees tens of metres across, and the
# lanes are the arena's width over this, thousands of waypoints for a typo of a millimetre.
MIN_SEARCH_LANE_M = 1.0


class TrackerMissionConfig(StrictModel):
    """The tracker's mission: explore until the ball is seen, report it, keep it in view."""

    # The tracker searches this high, above the target drone's highest (the scenario checks it),
    # and keeps above the ball by the height below, so that it never shares the grabber's
    # altitude band (m).
    takeoff_altitude_m: Pos = 12.0
    height_above_ball_m: NonNeg = 3.0
    # The image aim holds that height only at the stand-off: closer in, the ball sits lower in
    # the image and the aim pulls the tracker down with it.  Whatever the image asks, the
    # tracker stays this far above the target drone (the ball's estimated height plus the rod's
    # length), over the drone's and its own half-heights and the estimate's decimetres (m).
    min_height_above_drone_m: Pos = 1.0
    # Stand-off at which the tracker keeps the ball in view (m).
    standoff_m: Pos = 8.0
    # Ball reports to the grabber (Hz).
    report_rate_hz: Pos = 5.0
    # Search pattern: a lawnmower over the arena with this lane spacing (m), at this speed.
    search_lane_m: Annotated[Float, Field(ge=MIN_SEARCH_LANE_M)] = 14.0
    search_speed_mps: Pos = 6.0
    # Time constant of the low-pass on the ball velocity fed forward while tracking (s), as the
    # grabber's ball_velocity_filter_s.
    ball_velocity_filter_s: Pos = 1.0
    # It lands anyway after this long (s): at the guard's 1.5 m/s push, 5 m take under 4 s.
    clear_landing_timeout_s: Pos = 10.0
    # Before that it flies back over its take-off spot at the search's height, at this speed
    # (m/s), for at most this long (s): landed where it was, beside the scene's objects that the
    # downward rangefinder does not see, its legs came down on a 0.5 m box (collaborative_decoys,
    # 4 of 200).  False: it lands where it is.
    land_at_home: bool = True
    return_speed_mps: Pos = 4.0
    return_timeout_s: Pos = 60.0


class SeparationConfig(StrictModel):
    """The separation guard of each agent: every command is filtered so that it does not close
    on another of our UAVs within the guard distance, and pushes away from it.  Peers know each
    other only from the states they broadcast."""

    enabled: bool = True
    # Own-state broadcasts to the other UAVs (Hz): at 5 Hz a report is at most 0.2 s old plus
    # the link's latency, and the guard extrapolates it over its age.
    broadcast_rate_hz: Pos = 5.0
    # Inside this centre-to-centre distance of a peer no closing at all, and a push away (m):
    # twice the referee's 2 m, so that the lag of a UAV following its commands (half a second
    # at the speeds the braking curve leaves) stays well clear of the rule.
    guard_distance_m: Pos = 4.0
    # Outside it a UAV may close on a peer at most at sqrt(a (d - guard_distance_m)): the
    # braking curve of this deceleration a (m/s^2).  Well under the autopilot's 4 m/s^2, which
    # its jerk limit and velocity loop reach only after most of a second: a 3 m/s closing
    # starts to be shed 6 m outside the guard distance.
    braking_decel_mps2: Pos = 1.5
    # Speed of the push away from a peer per metre inside the guard distance (1/s), and its most.
    push_gain_1ps: Pos = 1.0
    max_push_mps: Pos = 1.5
    # A peer's report older than this is not trusted for its position (s): it may have gone
    # anywhere since (a lost link, a landed peer that stopped broadcasting).
    stale_s: Pos = 2.0


class LandingCheckConfig(StrictModel):
    """Where a UAV comes down at its mission's end: the target's column it keeps out of, and the
    look at a landing spot's footprint with the downward rangefinder before LAND
    (mission/landing_survey.py)."""

    # Before landing a UAV moves level until its column is this far (m) to the side of the
    # target's track (the tracker's, and the grabber's when it gives up with the ball still on
    # the rod): the drone's span and the rod's swing take under 1.5 m, the rest covers the
    # track's estimate and a path that curves.
    track_clearance_m: Pos = 5.0

    # Radius flown round the spot (m; 0: no survey): the grabber's retracted basket reaches
    # 0.7 m ahead of its centre, its propellers 0.4 m.
    survey_radius_m: NonNeg = 0.8
    # Speed along the survey's path (m/s), at most: round the circle it turns at no more than
    # half the UAV's gentle braking a (the grabber's egress deceleration), sqrt(a r / 2).
    survey_speed_mps: Annotated[Float, Field(gt=0, le=3.0)] = 0.8
    # A spot is taken this much farther (m) from where an object was seen than the survey's
    # radius: the next survey's circle then passes clear of that object's edge.
    clearance_margin_m: Pos = 0.5
    # Surveys before the UAV lands anyway (each followed by a way out when it saw something).
    max_surveys: Annotated[Int, Field(ge=1, le=5)] = 2


class UavConfig(StrictModel):
    name: Identifier
    role: Role = Role.IDLE
    start_m: Vec3 = (0.0, 0.0, 0.0)
    start_yaw_deg: Angle = 0.0
    # Altitude the UAV climbs to and holds when a run has nothing else for it to do (m).
    hold_altitude_m: Pos = 6.0
    airframe: AirframeConfig = AirframeConfig()
    autopilot: AutopilotConfig = AutopilotConfig()
    sensors: SensorNoiseConfig = SensorNoiseConfig()
    guidance: GuidanceConfig = GuidanceConfig()
    manipulator: ManipulatorConfig | None = None
    cameras: tuple[CameraConfig, ...] = ()
    grabber: GrabberMissionConfig = GrabberMissionConfig()
    tracker: TrackerMissionConfig = TrackerMissionConfig()
    landing: LandingCheckConfig = LandingCheckConfig()
    separation: SeparationConfig = SeparationConfig()

    @model_validator(mode="after")
    def _consistent(self) -> "UavConfig":
        if self.autopilot.max_speed_xy_mps > self.airframe.max_speed_mps:
            raise ValueError(
                f"autopilot.max_speed_xy_mps ({self.autopilot.max_speed_xy_mps}) is above the "
                f"airframe's limit airframe.max_speed_mps ({self.airframe.max_speed_mps})")
        if self.role == Role.GRABBER and self.manipulator is None:
            raise ValueError("a grabber needs a manipulator")
        if self.role == Role.GRABBER and self.grabber.lean_margin_deg >= self.manipulator.slot_half_angle_deg:
            raise ValueError(f"grabber.lean_margin_deg ({self.grabber.lean_margin_deg}) must be below "
                             f"manipulator.slot_half_angle_deg ({self.manipulator.slot_half_angle_deg}): no "
                             "lean of the rod would fit the slot")
        if self.manipulator is not None and self.manipulator.mass_kg >= self.airframe.mass_kg:
            raise ValueError(f"manipulator.mass_kg ({self.manipulator.mass_kg}) must be below airframe.mass_kg "
                             f"({self.airframe.mass_kg}), which includes it")
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise ValueError(f"camera names repeat: {names}")
        mounts = {c.mount for c in self.cameras}
        if CameraMount.END_EFFECTOR in mounts and self.manipulator is None:
            raise ValueError("an end_effector camera needs a manipulator")
        # The grabber finds and tracks the ball with its body camera and runs in with the one in
        # the basket (mission/grabber.py); the tracker searches with its first camera.
        if self.role == Role.GRABBER and not {CameraMount.BODY, CameraMount.END_EFFECTOR} <= mounts:
            raise ValueError("a grabber needs cameras on both mounts: one with mount body and one with "
                             "mount end_effector")
        if self.role == Role.TRACKER and not self.cameras:
            raise ValueError("a tracker needs a camera")
        return self


def mavic_airframe() -> AirframeConfig:
    """DJI Mavic Pro: about 0.73 kg, 0.335 m diagonal, 8.3 in props, up to 18 m/s."""
    return AirframeConfig(
        mass_kg=0.73, inertia_kgm2=(0.0035, 0.0035, 0.0065), arm_length_m=0.168,
        prop_radius_m=0.105, body_size_m=(0.2, 0.085, 0.06), thrust_to_weight=3.0,
        motor_time_constant_s=0.015, moment_constant_m=0.05, drag_coefficient=(0.012, 0.012, 0.03),
        max_speed_mps=18.0, color_rgba=(0.55, 0.55, 0.55, 1.0))


def mavic_autopilot() -> AutopilotConfig:
    return AutopilotConfig(max_speed_xy_mps=18.0)


class HoverPattern(StrictModel):
    type: Literal["hover"] = "hover"
    center_m: Vec3 = (0.0, 0.0, 8.0)

    def max_speed(self) -> float:
        return 0.0


class LinePattern(StrictModel):
    """Back and forth along a straight line of ``length_m`` centred on ``center_m``."""

    type: Literal["line"] = "line"
    center_m: Vec3 = (0.0, 0.0, 8.0)
    heading_deg: Angle = 0.0
    length_m: Pos = 20.0
    speed_mps: Pos = 1.0
    # Acceleration of the turn-arounds at the ends (m/s^2).
    turn_accel_mps2: Pos = 1.0
    # Where in its period the pattern is at t = 0 (fraction): 0 is the centre, heading out.
    phase: Phase = 0.0

    @model_validator(mode="after")
    def _room_to_turn(self) -> "LinePattern":
        if self.speed_mps ** 2 / self.turn_accel_mps2 > self.length_m:
            raise ValueError(
                f"length_m ({self.length_m}) is too short to reach speed_mps ({self.speed_mps}) "
                f"and turn at turn_accel_mps2 ({self.turn_accel_mps2})")
        return self

    def max_speed(self) -> float:
        return self.speed_mps


class Figure8Pattern(StrictModel):
    """Lemniscate of Gerono-like figure of eight, ``width_m`` end to end (MBZIRC: about 25 m)."""

    type: Literal["figure8"] = "figure8"
    center_m: Vec3 = (0.0, 0.0, 8.0)
    heading_deg: Angle = 0.0
    width_m: Pos = 25.0
    speed_mps: Annotated[Float, Field(ge=1.0, le=8.0)] = 5.0
    # Where in its period the pattern is at t = 0 (fraction of the perimeter).
    phase: Phase = 0.0

    def max_speed(self) -> float:
        return self.speed_mps


Pattern = Annotated[HoverPattern | LinePattern | Figure8Pattern, Field(discriminator="type")]


# Largest drag coefficient: a flat plate face on has 1.2, a cup open to the flow 1.4; no shape 2.
MAX_DRAG_CD = 2.0
DragCd = Annotated[Float, Field(ge=0, le=MAX_DRAG_CD)]


class RodBallConfig(StrictModel):
    """The 1.5 m rod on a 2-DoF joint under the target and the 18 cm red ball at its end."""

    rod_length_m: Pos = 1.5
    rod_radius_m: PartSize = 0.006
    rod_mass_kg: PartMass = 0.05
    ball_diameter_m: PartSize = 0.18
    # A light foam ball, as used in MBZIRC 2020 Challenge 1.
    ball_mass_kg: PartMass = 0.06
    # The ball comes off when the force in its attachment exceeds this (N).
    detach_force_n: Pos = 3.0
    ball_drag_cd: DragCd = 0.47
    rod_drag_cd: DragCd = 1.1
    # Damping in the 2-DoF joint (N m s / rad): friction in the pivot.
    joint_damping: NonNeg = 0.002
    # Swing of the rod at the start (deg about the target's x and y axes).
    initial_swing_deg: tuple[Angle, Angle] = (0.0, 0.0)
    ball_rgba: tuple[Unit, Unit, Unit, Unit] = (0.85, 0.05, 0.05, 1.0)


class TargetConfig(StrictModel):
    name: Identifier = "target"
    airframe: AirframeConfig = Field(default_factory=mavic_airframe)
    autopilot: AutopilotConfig = Field(default_factory=mavic_autopilot)
    pattern: Pattern = HoverPattern()
    rod: RodBallConfig = RodBallConfig()

    @model_validator(mode="after")
    def _speed(self) -> "TargetConfig":
        if self.pattern.max_speed() > self.airframe.max_speed_mps:
            raise ValueError(
                f"pattern.speed_mps ({self.pattern.max_speed()}) is above the target's limit "
                f"airframe.max_speed_mps ({self.airframe.max_speed_mps})")
        return self


class ObjectKind(str, enum.Enum):
    DECOY_BOX = "decoy_box"
    DECOY_BALL = "decoy_ball"
    ROOF = "roof"
    OBSTACLE = "obstacle"


class StaticObjectConfig(StrictModel):
    """A static object of the scene: the decoys of the perception tests, or an obstacle."""

    name: Identifier
    kind: ObjectKind
    position_m: Vec3
    # Box half sizes (decoy_box, roof, obstacle) or (ball radius, pole height, -) for decoy_ball.
    size_m: tuple[Pos, Pos, Pos] = (0.5, 0.5, 0.5)
    yaw_deg: Angle = 0.0
    rgba: tuple[Unit, Unit, Unit, Unit] = (0.8, 0.05, 0.05, 1.0)


class RenderConfig(StrictModel):
    """Renderer quality.  Shadows, reflections and multisampling cost 2-10x the render time on a
    CPU (Mesa) and add nothing the detectors need, so they are off by default."""

    shadows: bool = False
    reflections: bool = False
    multisamples: Annotated[Int, Field(ge=0, le=16)] = 0
    chase_width: ImageSide = 640
    chase_height: ImageSide = 480
    # Chase camera position (m, world); it keeps the target drone in view.  None places it
    # beside the UAVs' start and the target so that all of them are in the picture.
    chase_position_m: Vec3 | None = None
    chase_fovy_deg: Annotated[Float, Field(ge=MIN_FOV_DEG, le=MAX_FOV_DEG)] = 55.0


class CommsConfig(StrictModel):
    """The radio link between our UAVs' agents."""

    latency_s: NonNeg = 0.05
    latency_jitter_s: NonNeg = 0.02
    drop_rate: Annotated[Float, Field(ge=0, le=1)] = 0.05
    # Most messages a sender may put on the link per second; more are dropped.
    max_rate_hz: Pos = 20.0


class TargetRanges(StrictModel):
    """Where the target flies and how, drawn per trial (None: the scenario's own value)."""

    center_x_m: Range | None = None
    center_y_m: Range | None = None
    # Height of the pattern's centre: the target drone's, the ball hangs a rod's length below.
    altitude_m: NonNegRange | None = None
    heading_deg: AngleRange | None = None
    speed_mps: NonNegRange | None = None
    # Fraction of the pattern's period at t = 0.
    phase: Annotated[tuple[Phase, Phase], AfterValidator(_ordered)] | None = None
    # Amplitude of the rod's swing at the start (deg), in a direction drawn uniformly.
    swing_deg: NonNegRange | None = None


class StartRanges(StrictModel):
    """Where our UAVs take off: at a horizontal distance from the target's drawn centre, at a
    bearing from it, with a yaw; each UAV draws its own."""

    distance_m: NonNegRange | None = None
    bearing_deg: AngleRange = (-180.0, 180.0)
    yaw_deg: AngleRange | None = None
    # Closest two take-off spots may be (m): two quadrotors side by side on the ground would
    # start inside the referee's separation.
    min_spacing_m: Pos = 4.0
    # Take-off spots stay this far inside the arena's fence (m).
    fence_margin_m: NonNeg = 5.0


class WindRanges(StrictModel):
    """The mean wind, drawn per trial.  Turbulence follows the drawn speed (W20 = the mean
    speed, as the scenario defaults do)."""

    speed_mps: Annotated[tuple[WindSpeed, WindSpeed], AfterValidator(_ordered)] | None = None
    direction_deg: AngleRange | None = None


class RandomizeConfig(StrictModel):
    """Ranges of the conditions a campaign trial draws from its seed (DESIGN.md: trials are
    drawn, not repeated).  ``aircatch run SCENARIO --seed N`` replays trial N."""

    target: TargetRanges = TargetRanges()
    uav_start: StartRanges = StartRanges()
    wind: WindRanges = WindRanges()
    # How far (m, horizontally) the operator's prior (grabber.initial_guess_m) is from the
    # ball's drawn starting point, in a direction drawn uniformly.
    prior_error_m: NonNegRange | None = None
    # Each camera's calibration error, uniform in +-this on each axis (deg).
    mount_error_deg: Annotated[Float, Field(ge=0, le=10)] = 0.0
    # The scene's static decoys (decoy_box, decoy_ball, roof) placed this far (m, horizontally)
    # from a point of the target's path drawn uniformly along it.
    decoys_from_path_m: NonNegRange | None = None


class RefereeConfig(StrictModel):
    """The referee's rules (experiments/referee.py), judged on ground truth."""

    # Closest two of our airborne UAVs may come, centre to centre (m): closer is a separation
    # failure that ends the run.  Two quadrotors of 0.76 m span, propellers included, and the
    # wash under each: 2 m leaves a little more than a span between their propeller discs.
    min_separation_m: Pos = 2.0


class Scenario(StrictModel):
    name: ScenarioName
    description: str = ""
    seed: Annotated[Int, Field(ge=0, le=MAX_SEED)] = 0
    sim: SimConfig = SimConfig()
    arena: ArenaConfig = ArenaConfig()
    wind: WindConfig = WindConfig()
    uavs: tuple[UavConfig, ...] = Field(min_length=1)
    target: TargetConfig = TargetConfig()
    objects: tuple[StaticObjectConfig, ...] = ()
    render: RenderConfig = RenderConfig()
    comms: CommsConfig = CommsConfig()
    referee: RefereeConfig = RefereeConfig()
    randomize: RandomizeConfig | None = None

    @model_validator(mode="after")
    def _consistent(self) -> "Scenario":
        names = [u.name for u in self.uavs] + [self.target.name] + [o.name for o in self.objects]
        if len(set(names)) != len(names):
            raise ValueError(f"names of UAVs, target and objects must be unique: {names}")
        top = self.target.pattern.center_m[2]
        if self.target.rod.rod_length_m >= self.arena.height:
            raise ValueError(
                f"target.rod.rod_length_m ({self.target.rod.rod_length_m}) is not below the "
                f"arena height arena.height ({self.arena.height})")
        if top - self.target.rod.rod_length_m - self.target.rod.ball_diameter_m < 0.3:
            raise ValueError(
                f"target.pattern.center_m altitude {top} m leaves the ball on the ground with a "
                f"{self.target.rod.rod_length_m} m rod")
        if top > self.arena.height:
            raise ValueError(f"target.pattern.center_m altitude {top} m is above arena.height")
        for u in self.uavs:
            if abs(u.start_m[0]) > self.arena.size_x / 2 or abs(u.start_m[1]) > self.arena.size_y / 2 \
                    or not 0.0 <= u.start_m[2] <= self.arena.height:
                raise ValueError(f"uavs.{u.name}.start_m {u.start_m} is outside the arena")
            sep = u.separation
            if sep.enabled and sep.guard_distance_m <= self.referee.min_separation_m:
                raise ValueError(
                    f"uavs.{u.name}.separation.guard_distance_m ({sep.guard_distance_m}) must exceed "
                    f"referee.min_separation_m ({self.referee.min_separation_m}): the guard acts before the rule")
            # What an agent sends each second, all on one rate-limited link: its own state and,
            # for a tracker, the ball reports.
            rate = u.separation.broadcast_rate_hz + (u.tracker.report_rate_hz if u.role == Role.TRACKER else 0.0)
            if rate > self.comms.max_rate_hz:
                raise ValueError(
                    f"uavs.{u.name}: separation.broadcast_rate_hz plus tracker.report_rate_hz ({rate} Hz) "
                    f"exceed comms.max_rate_hz ({self.comms.max_rate_hz})")
        if self.randomize is not None:
            self._check_ranges(self.randomize)
        else:
            self._check_target_in_arena(None)
        self._check_tracker_above_target()
        self._check_tracker_aim_in_view()
        self._check_motors_resolved()
        self._check_gains_resolved()
        self._check_message_rates()
        return self

    def _check_gains_resolved(self) -> None:
        """Each proportional gain of the autopilot's cascade is resolved by the control rate."""
        period = 1.0 / self.sim.control_rate_hz
        pilots = [(f"uavs.{u.name}", u.autopilot) for u in self.uavs] + [("target", self.target.autopilot)]
        for where, ap in pilots:
            for name in _AUTOPILOT_P_GAINS:
                k = getattr(ap, name)
                if k * period >= _MAX_GAIN_TIMES_PERIOD:
                    raise ValueError(
                        f"{where}.autopilot.{name} ({k}) times the control period must stay below "
                        f"{_MAX_GAIN_TIMES_PERIOD}: at sim.control_rate_hz {self.sim.control_rate_hz} Hz "
                        f"it may be at most {_MAX_GAIN_TIMES_PERIOD * self.sim.control_rate_hz:g}")

    def _check_motors_resolved(self) -> None:
        """Each motor's lag spans a few physics steps: MuJoCo's Euler step of a first-order lag
        shorter than it is wrong and, under half of it, unstable."""
        step = 1.0 / self.sim.physics_rate_hz
        frames = [(f"uavs.{u.name}", u.airframe) for u in self.uavs] + [("target", self.target.airframe)]
        for where, af in frames:
            if af.motor_time_constant_s < _STEPS_PER_MOTOR_LAG * step:
                raise ValueError(
                    f"{where}.airframe.motor_time_constant_s ({af.motor_time_constant_s} s) must span "
                    f"{_STEPS_PER_MOTOR_LAG} physics steps of sim.physics_rate_hz ({self.sim.physics_rate_hz} Hz)")

    def _check_message_rates(self) -> None:
        """Messages go out at guidance steps, and each must come often enough that its receivers
        do not take it for stale between two."""
        guidance = self.sim.guidance_rate_hz
        for u in self.uavs:
            sep = u.separation
            if sep.enabled and sep.broadcast_rate_hz > guidance:
                raise ValueError(f"uavs.{u.name}.separation.broadcast_rate_hz ({sep.broadcast_rate_hz}) must not "
                                 f"exceed sim.guidance_rate_hz ({guidance}): states go out at guidance steps")
            for peer in self.uavs:
                if peer is not u and sep.enabled and peer.separation.enabled \
                        and 1.0 / sep.broadcast_rate_hz >= peer.separation.stale_s:
                    raise ValueError(
                        f"uavs.{u.name}.separation.broadcast_rate_hz ({sep.broadcast_rate_hz}) sends less often "
                        f"than uavs.{peer.name}.separation.stale_s ({peer.separation.stale_s} s): the peer would "
                        "take every state for stale")
            if u.role != Role.TRACKER:
                continue
            rate = u.tracker.report_rate_hz
            if rate > guidance:
                raise ValueError(f"uavs.{u.name}.tracker.report_rate_hz ({rate}) must not exceed "
                                 f"sim.guidance_rate_hz ({guidance}): reports go out at guidance steps")
            for g in self.uavs:
                if g.role == Role.GRABBER and 1.0 / rate >= g.grabber.stale_report_s:
                    raise ValueError(
                        f"uavs.{u.name}.tracker.report_rate_hz ({rate}) reports less often than "
                        f"uavs.{g.name}.grabber.stale_report_s ({g.grabber.stale_report_s} s): the grabber "
                        "would take every report for stale")

    def _check_tracker_above_target(self) -> None:
        """A tracker's search altitude clears the highest the target drone can fly: its lanes
        cross the target's area blind, and a target drawn into its band meets it."""
        drawn = self.randomize.target.altitude_m if self.randomize is not None else None
        top = drawn[1] if drawn is not None else self.target.pattern.center_m[2]
        for u in self.uavs:
            if u.role == Role.TRACKER and u.tracker.takeoff_altitude_m < top + _SEARCH_ABOVE_TARGET_M:
                raise ValueError(
                    f"uavs.{u.name}.tracker.takeoff_altitude_m ({u.tracker.takeoff_altitude_m} m) must clear the "
                    f"target's highest altitude ({top} m) by {_SEARCH_ABOVE_TARGET_M} m")

    def _check_tracker_aim_in_view(self) -> None:
        """A tracker holds the ball height_above_ball_m below it at standoff_m, so its camera
        sees the ball that far below the horizon: the camera's pitch must put that direction
        inside its image with room for the vehicle's own pitching."""
        for u in self.uavs:
            if u.role != Role.TRACKER or not u.cameras:
                continue
            cam, tc = u.cameras[0], u.tracker
            aim_deg = -math.degrees(math.atan2(tc.height_above_ball_m, tc.standoff_m))
            room = cam.fovy_deg / 2 - _TRACKER_AIM_MARGIN_DEG
            if abs(aim_deg - cam.pitch_up_deg) > room:
                raise ValueError(
                    f"uavs.{u.name}.cameras.{cam.name}.pitch_up_deg ({cam.pitch_up_deg}) puts the tracker's aim "
                    f"({aim_deg:.1f} deg: tracker.height_above_ball_m over tracker.standoff_m) "
                    f"{abs(aim_deg - cam.pitch_up_deg):.1f} deg from the camera's axis; at most {room:.1f} deg "
                    f"(half the {cam.fovy_deg} deg field of view less {_TRACKER_AIM_MARGIN_DEG} deg for the "
                    f"vehicle's pitch)")

    def _check_target_in_arena(self, r: RandomizeConfig | None) -> None:
        """The target's pattern, wherever its centre is drawn, stays in the arena."""
        ar, pat = self.arena, self.target.pattern
        # Reach of the pattern from its centre (m).
        reach = {"hover": 0.0, "line": getattr(pat, "length_m", 0.0) / 2,
                 "figure8": getattr(pat, "width_m", 0.0) / 2}[pat.type]
        for axis, half in (("x", ar.size_x / 2), ("y", ar.size_y / 2)):
            rng = getattr(r.target, f"center_{axis}_m") if r is not None else None
            lo, hi = rng if rng is not None else (pat.center_m["xy".index(axis)],) * 2
            if lo - reach < -half or hi + reach > half:
                field = f"randomize.target.center_{axis}_m [{lo}, {hi}]" if rng is not None else \
                    f"target.pattern.center_m {axis} ({lo})"
                raise ValueError(f"{field} with the pattern's reach of {reach} m leaves the arena (+-{half} m)")

    def _check_ranges(self, r: RandomizeConfig) -> None:
        """Ranges that no trial could fly: outside the arena, too fast, on a pattern without it."""
        tg, ar, pat = self.target, self.arena, self.target.pattern
        self._check_target_in_arena(r)
        if r.target.altitude_m is not None:
            lo, hi = r.target.altitude_m
            low_ball = lo - tg.rod.rod_length_m - tg.rod.ball_diameter_m
            if low_ball < 0.3:
                raise ValueError(f"randomize.target.altitude_m low {lo} m leaves the ball on the ground "
                                 f"with a {tg.rod.rod_length_m} m rod")
            if hi > ar.height:
                raise ValueError(f"randomize.target.altitude_m high {hi} m is above arena.height ({ar.height} m)")
        if r.target.speed_mps is not None:
            lo, hi = r.target.speed_mps
            if pat.type == "hover":
                raise ValueError("randomize.target.speed_mps: a hover pattern has no speed")
            if lo <= 0:
                raise ValueError(f"randomize.target.speed_mps low ({lo}) must be above 0 for a moving pattern")
            if hi > tg.airframe.max_speed_mps:
                raise ValueError(f"randomize.target.speed_mps high ({hi}) is above the target's limit "
                                 f"airframe.max_speed_mps ({tg.airframe.max_speed_mps})")
            if pat.type == "line" and hi ** 2 / pat.turn_accel_mps2 > pat.length_m:
                raise ValueError(f"randomize.target.speed_mps high ({hi}) cannot be reached and turned on the "
                                 f"line's length_m ({pat.length_m}) at turn_accel_mps2 ({pat.turn_accel_mps2})")
            if pat.type == "figure8" and not 1.0 <= lo <= hi <= 8.0:
                raise ValueError(f"randomize.target.speed_mps [{lo}, {hi}] must lie in the figure of eight's "
                                 f"1-8 m/s")
        if r.target.phase is not None and pat.type == "hover":
            raise ValueError("randomize.target.phase: a hover pattern has no phase")
        if r.uav_start.distance_m is not None:
            lo, _ = r.uav_start.distance_m
            free = min(ar.size_x, ar.size_y) / 2 - r.uav_start.fence_margin_m
            if lo > free + max(ar.size_x, ar.size_y) / 2:
                raise ValueError(f"randomize.uav_start.distance_m low ({lo} m) puts every start outside the arena")
        if r.prior_error_m is not None and not any(
                u.role == Role.GRABBER and u.grabber.initial_guess_m is not None for u in self.uavs):
            raise ValueError("randomize.prior_error_m: no grabber has a prior (grabber.initial_guess_m) to offset")
        if r.decoys_from_path_m is not None and not any(o.kind != ObjectKind.OBSTACLE for o in self.objects):
            raise ValueError("randomize.decoys_from_path_m: the scenario has no decoy in objects")

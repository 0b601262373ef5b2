"""Typed messages that cross layers.

Every layer may import this module and nothing else of another layer's internals.  Each message is
a small frozen dataclass with a time stamp ``t`` (s, simulation time in the simulator), and every
field names its unit and frame.  Frames: world ``W`` is ENU with z up, body ``B`` is FLU (x
forward, y left, z up), camera ``C`` is OpenCV's (x right, y down, z along the optical axis).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from aircatch.errors import InvalidStateError


def _finite(name: str, *arrays: np.ndarray | float) -> None:
    for a in arrays:
        # math.isfinite for scalars: numpy's ufunc on a single float costs about 3 us, and
        # every message a vehicle or guidance loop sends is checked.
        ok = math.isfinite(a) if isinstance(a, (int, float)) else np.isfinite(a).all()
        if not ok:
            raise InvalidStateError(f"{name} holds a non-finite value: {a!r}")


@dataclass(frozen=True)
class VehicleState:
    """Own state of a vehicle as its autopilot reports it.

    Attributes
    ----------
    t : float
        Time of validity (s).
    p_W : (3,) ndarray
        Position of the body origin in the world frame (m, ENU).
    v_W : (3,) ndarray
        Velocity in the world frame (m/s).
    q_WB : (4,) ndarray
        Attitude, unit quaternion (w, x, y, z) rotating body vectors into the world frame.
    omega_B : (3,) ndarray
        Body angular rates (rad/s, FLU).
    armed : bool
        Motors armed.
    """

    t: float
    p_W: np.ndarray
    v_W: np.ndarray
    q_WB: np.ndarray
    omega_B: np.ndarray
    armed: bool = True

    def __post_init__(self) -> None:
        _finite("VehicleState", self.t, self.p_W, self.v_W, self.q_WB, self.omega_B)

    @property
    def yaw(self) -> float:
        """Heading (rad, ENU: 0 along world x, positive counter-clockwise)."""
        w, x, y, z = self.q_WB
        return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


@dataclass(frozen=True)
class BodyVelocityCommand:
    """Velocity set-point in the body frame levelled by yaw, plus a yaw rate (eqs. 1-3 output).

    ``v_B`` is (forward, left, up) in m/s in the heading frame (body FLU with roll and pitch
    removed, as ArduCopter interprets MAV_FRAME_BODY_OFFSET_NED velocities), ``yaw_rate`` in rad/s,
    positive counter-clockwise seen from above.
    """

    t: float
    v_B: np.ndarray
    yaw_rate: float

    def __post_init__(self) -> None:
        _finite("BodyVelocityCommand", self.t, self.v_B, self.yaw_rate)


@dataclass(frozen=True)
class PositionCommand:
    """World position set-point (m, ENU) and heading (rad); ``yaw=None`` keeps the heading."""

    t: float
    p_W: np.ndarray
    yaw: float | None = None

    def __post_init__(self) -> None:
        _finite("PositionCommand", self.t, self.p_W)
        if self.yaw is not None:
            _finite("PositionCommand.yaw", self.yaw)


class EventKind(enum.Enum):
    """What happens in a run: the world reports the physical facts (release, switch, contacts,
    touch-downs, geofence), the referee its verdicts on them (collision, separation)."""

    BALL_RELEASED = "ball_released"
    GRAB_SWITCH_CLOSED = "grab_switch_closed"
    CONTACT = "contact"
    GROUND_CONTACT = "ground_contact"
    GEOFENCE_BREACH = "geofence_breach"
    COLLISION = "collision"
    SEPARATION = "separation"


class Part(enum.Enum):
    """The part of a body that a contact touched."""

    AIRFRAME = "airframe"          # one of our UAVs: body, arms, propellers, legs
    MANIPULATOR = "manipulator"    # one of our UAVs: rack, ring, claws, basket walls and base
    DRONE = "drone"                # the target drone's airframe
    ROD = "rod"                    # the rod under the target drone
    BALL = "ball"
    GROUND = "ground"
    OBJECT = "object"              # a static object of the scene (decoy, roof, obstacle)


@dataclass(frozen=True)
class Touch:
    """One side of a contact: the body (a UAV's or the target's name, ``ball``, ``ground`` or
    ``object``), its part, and the geom that touched (e.g. ``grabber_prop0``)."""

    body: str
    part: Part
    geom: str

    def __str__(self) -> str:
        # "grabber airframe (grabber_prop0)", "target rod (target_rod)", "ball", "object (roof)"
        name = self.body if self.body == self.part.value else f"{self.body} {self.part.value}"
        return name if self.geom == self.body else f"{name} ({self.geom})"


@dataclass(frozen=True)
class Event:
    """A time-stamped event.  ``subject`` names the UAV (or the ball); ``value`` carries the
    measured quantity where there is one (the release force in N, a separation in m);
    ``contact`` the two sides of a contact (CONTACT events, and the collisions judged on them)."""

    t: float
    kind: EventKind
    subject: str
    detail: str = ""
    value: float | None = None
    contact: tuple[Touch, Touch] | None = None

    def to_dict(self) -> dict:
        d = {"t": round(self.t, 4), "kind": self.kind.value, "subject": self.subject,
             "detail": self.detail, "value": self.value}
        if self.contact is not None:
            d["contact"] = [{"body": c.body, "part": c.part.value, "geom": c.geom} for c in self.contact]
        return d


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics (px).  MuJoCo renders an ideal pinhole, so there is no distortion."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class CameraFrame:
    """One image with what is needed to interpret it.

    ``image`` is (H, W, 3) uint8 RGB; ``R_WC`` (3, 3) and ``p_W`` (3,) give the camera pose in
    the world (camera axes in OpenCV convention).
    """

    t: float
    camera: str
    image: np.ndarray
    intrinsics: CameraIntrinsics
    R_WC: np.ndarray
    p_W: np.ndarray


@dataclass(frozen=True)
class WindSample:
    """Air velocity at a point (m/s, world frame): mean wind + turbulence + gust."""

    t: float
    v_W: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass(frozen=True)
class BallDetection:
    """One ball found in one image by the shape-and-colour detector.

    Attributes
    ----------
    t : float
        Time of the image (s).
    u, v : float
        Centre of the fitted image circle (px, sub-pixel; (0, 0) is the centre of the top-left
        pixel, u right, v down).
    diameter_px : float
        Diameter of the fitted image circle (px).
    score : float
        Shape score in [0, 1]: arc coverage times fill ratio; higher is rounder and fuller.
    border_cut : bool
        The ball is cut by the image (or region-of-interest) border; centre and diameter come
        from the visible arc only.
    cov_uv : (2, 2) ndarray
        Covariance of (u, v) (px^2).
    diameter_sigma_px : float
        1-sigma uncertainty of ``diameter_px`` (px).
    """

    t: float
    u: float
    v: float
    diameter_px: float
    score: float
    border_cut: bool
    cov_uv: np.ndarray
    diameter_sigma_px: float

    def __post_init__(self) -> None:
        _finite("BallDetection", self.t, self.u, self.v, self.diameter_px, self.cov_uv,
                self.diameter_sigma_px)


class TrackState(enum.Enum):
    """Life cycle of the ball track."""

    TENTATIVE = "tentative"  # seen, not yet confirmed by enough hits
    CONFIRMED = "confirmed"  # associated with a detection in the latest frame
    COASTING = "coasting"  # confirmed before, missed lately: predicted only
    LOST = "lost"  # coasted longer than allowed; reported once, then dropped


@dataclass(frozen=True)
class BallTrack:
    """Kalman estimate of the ball in the image (the x_i, y_i of eqs. 1-2 and their rates).

    Attributes
    ----------
    t : float
        Time of validity (s).
    track_id : int
        Identity of the track, kept through coasting and re-acquisition.
    state : TrackState
    u, v : float
        Image position of the ball's centre (px).
    d : float
        Apparent diameter (px).
    du, dv : float
        Image velocity of the centre (px/s).
    dd : float
        Rate of change of the apparent diameter (px/s).
    covariance : (6, 6) ndarray
        Covariance of [u, v, d, du, dv, dd] (px^2, px^2/s, px^2/s^2).
    time_since_seen : float
        Time since the last associated detection (s); 0 when seen in this frame.
    """

    t: float
    track_id: int
    state: TrackState
    u: float
    v: float
    d: float
    du: float
    dv: float
    dd: float
    covariance: np.ndarray
    time_since_seen: float = 0.0

    def __post_init__(self) -> None:
        _finite("BallTrack", self.t, self.u, self.v, self.d, self.du, self.dv, self.dd,
                self.covariance)


@dataclass(frozen=True)
class BallEstimate:
    """Ball position from one camera's track or detection and the ball's known size.

    Attributes
    ----------
    t : float
        Time of validity (s).
    range_m : float
        Distance from the camera centre to the ball's centre (m): the r of eq. 3.
    range_sigma_m : float
        1-sigma uncertainty of ``range_m`` (m).
    range_rate_mps : float
        Rate of change of ``range_m`` (m/s), the r-dot of eq. 3; 0 from a single detection.
    p_C : (3,) ndarray
        Ball centre in the camera frame (m, OpenCV axes).
    cov_C : (3, 3) ndarray
        Covariance of ``p_C`` (m^2).
    p_W : (3,) ndarray or None
        Ball centre in the world frame (m, ENU); None when the camera pose was not given.
    cov_W : (3, 3) ndarray or None
        Covariance of ``p_W`` (m^2), camera pose taken as exact.
    """

    t: float
    range_m: float
    range_sigma_m: float
    range_rate_mps: float
    p_C: np.ndarray
    cov_C: np.ndarray
    p_W: np.ndarray | None = None
    cov_W: np.ndarray | None = None

    def __post_init__(self) -> None:
        _finite("BallEstimate", self.t, self.range_m, self.range_sigma_m, self.range_rate_mps,
                self.p_C, self.cov_C)
        if (self.p_W is None) != (self.cov_W is None):
            raise InvalidStateError("BallEstimate: p_W and cov_W must be given together")
        if self.p_W is not None:
            _finite("BallEstimate.p_W", self.p_W, self.cov_W)


@dataclass(frozen=True)
class CameraObservation:
    """What one camera of a UAV delivers per frame to the onboard perception: the ball
    detections (from the image pipeline, or from the fast camera model) with the camera's
    intrinsics and pose at the time of the frame.

    Attributes
    ----------
    t : float
        Time of the frame (s).
    camera : str
        Camera name.
    detections : tuple of BallDetection
        Ball candidates, best first (may be empty).
    intrinsics : CameraIntrinsics
    R_WC : (3, 3) ndarray
        Camera axes (OpenCV) in the world frame at ``t``.
    p_W : (3,) ndarray
        Camera centre in the world frame (m).
    image : (H, W, 3) uint8 ndarray or None
        The rendered frame in render mode (for videos); None in model mode.
    drone_boxes : tuple of (x0, y0, x1, y1, score)
        Drone detections (px) where the drone detector ran; empty otherwise.
    drone_checked : bool
        Whether the drone detector ran on this frame, so that no box means no drone found.
    R_WB : (3, 3) ndarray or None
        The vehicle's body attitude the camera pose was computed from (its estimate at ``t``).
    p_WB : (3,) ndarray or None
        The vehicle's position the camera pose was computed from (m).

    The pose is the UAV's own (:mod:`aircatch.sensors.camera_pose`: its state estimate, the
    mount as calibrated, the estimated arm extension), in simulation as in flight.
    """

    t: float
    camera: str
    detections: tuple
    intrinsics: CameraIntrinsics
    R_WC: np.ndarray
    p_W: np.ndarray
    image: np.ndarray | None = None
    drone_boxes: tuple = ()
    R_WB: np.ndarray | None = None
    p_WB: np.ndarray | None = None
    drone_checked: bool = False


@dataclass(frozen=True)
class BallReport:
    """A UAV's estimate of the ball in the world, as broadcast to the others.

    ``t`` is the time of validity (s), ``p_W`` (m) and ``v_W`` (m/s) are in the world frame,
    ``cov_p`` (3, 3) is the position covariance (m^2), ``sender`` the reporting UAV and ``seq``
    a per-sender sequence number (a replayed or reordered report is recognisable by it).
    """

    t: float
    sender: str
    p_W: np.ndarray
    v_W: np.ndarray
    cov_p: np.ndarray
    seq: int

    def __post_init__(self) -> None:
        _finite("BallReport", self.t, self.p_W, self.v_W, self.cov_p)


@dataclass(frozen=True)
class GrabReport:
    """The grabber's word that the ball is in its basket (``grabbed``) or that it gave up."""

    t: float
    sender: str
    grabbed: bool
    seq: int


@dataclass(frozen=True)
class PeerState:
    """A UAV's own state estimate as broadcast to the others, for keeping apart.

    ``t`` is the time of validity (s), ``p_W`` (m) and ``v_W`` (m/s) the sender's estimated
    position and velocity in the world frame (ENU), ``right_of_way`` says that the sender keeps
    its course (the grabber in its terminal phase) and expects the others to give way, ``seq``
    a per-sender sequence number.
    """

    t: float
    sender: str
    p_W: np.ndarray
    v_W: np.ndarray
    right_of_way: bool
    seq: int

    def __post_init__(self) -> None:
        _finite("PeerState", self.t, self.p_W, self.v_W)


@dataclass(frozen=True)
class OperatorAbort:
    """An operator's order to every UAV to abort the mission (the runner lands or returns)."""

    t: float
    sender: str
    reason: str = ""


@dataclass(frozen=True)
class AbortAck:
    """A UAV's word that it took an operator's abort: ``state`` is its safety state after it
    (``aborted``; ``pilot`` where a pilot flies it and aircatch no longer commands)."""

    t: float
    sender: str
    state: str


@dataclass(frozen=True)
class PeerStatus:
    """A UAV's 1 Hz word that it is alive: its mission state and whether it is armed.  The agents
    ignore it; the runners' lost-comms failsafe watches for it."""

    t: float
    sender: str
    state: str
    armed: bool


@dataclass(frozen=True)
class Hello:
    """The network comms' handshake: a receiver's answer to a datagram that did not carry the
    receiver's current epoch, so that the sender learns it (:mod:`aircatch.mission.udp_comms`).
    Its epoch travels in the datagram's envelope; the bus delivers it to no agent."""

    t: float
    sender: str

"""The onboard agent of one UAV: cameras and messages in, vehicle commands out.

The same agent runs in the simulator (stepped in lockstep with physics) and on hardware (in a
real-time loop): it reads time only from its argument, talks to the autopilot only through the
:class:`Vehicle` interface and to the other UAVs only through the bus.  Every command it sends
goes through the separation guard (:mod:`aircatch.mission.separation`), fed by the states the
agents broadcast.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from aircatch.config.models import Scenario, SeparationConfig, UavConfig
from aircatch.control.multirotor import G
from aircatch.geometry.rotations import quat_to_matrix
from aircatch.guidance.ball_feedforward import BallFeedForward
from aircatch.guidance.image_pd import ImageTarget
from aircatch.messages import BodyVelocityCommand, PeerState, PositionCommand, VehicleState
from aircatch.mission.comms import MessageBus
from aircatch.mission.landing_survey import LandingSurvey
from aircatch.mission.separation import PeerPrediction, PeerTable, guard_velocity, landing_escape
from aircatch.perception.cascade import CascadeParams
from aircatch.perception.ball_perception import BallPerception, CameraView
from aircatch.sensors.ball_camera import BallCamera
from aircatch.vehicle.interface import Vehicle


@dataclass(frozen=True)
class TargetKnowledge:
    """What the rules of the task tell every UAV about the target: the ball's diameter and the
    length of the rod it hangs from (m)."""

    ball_diameter_m: float
    rod_length_m: float
    # Width of the target drone as the drone detector's box sees it (m): the cascade's value
    # (a Mavic with its propellers, over its headings), so both read the same box alike.
    drone_width_m: float = CascadeParams.drone_width_m
    # The lowest the ball's centre hangs above the ground (m): the target's lowest altitude less
    # the rod and the ball's radius; None where nothing is known of it.
    lowest_ball_m: float | None = None

    @classmethod
    def from_scenario(cls, sc: Scenario) -> TargetKnowledge:
        """What the task's rules give: the rod, the ball and the band the target flies in (the
        drawn altitudes' lowest where the scenario draws them, else its pattern's height)."""
        rod = sc.target.rod
        drawn = sc.randomize.target.altitude_m if sc.randomize is not None else None
        lowest_target = drawn[0] if drawn is not None else sc.target.pattern.center_m[2]
        return cls(rod.ball_diameter_m, rod.rod_length_m,
                   lowest_ball_m=lowest_target - rod.rod_length_m - 0.5 * rod.ball_diameter_m)


# The rangefinder's surface (the estimated height less the reading) moves smoothly as the EKF's
# height wanders (the gnss preset's 1.5 m over a minute, its velocity error carried into it: 0.4 m
# within a second in collaborative_decoys 3), and steps at an object's edge.  So an object is told
# by its edge: a step up by this much (m) from one reading to the next, at the guidance rate, puts
# the UAV over a roof or a box (collaborative_decoys: the red roof's 3 m building, the 1 m box)
# until a step down; elsewhere the surface is the ground.  Between two readings the estimate's
# drift and the LW20's 1 cm of noise move it by centimetres.  Held instead to a fixed height over a
# slowly followed ground, the ground lagged the estimate 0.56 m as the grabber crossed the roof,
# read as a roof from then on, and the landing's way out flew the grabber off that "roof" and onto
# the real one (collaborative_decoys 3, 26).  A rounded top (a ball on a pole seen from beside
# it) has no edge to step down from: the surface back within the step of the ground it left is
# the ground again (collaborative_decoys 89: over an "object" for 50 s, the grabber landed on
# the roof's edge).  Objects standing on objects are not told apart: the surface after a step
# down is the ground.
_EDGE_STEP_M = 0.3
# The ground seen below for this long (s) before the way down counts as clear: at the landing
# escape's 1.5 m/s, the propellers' reach past the roof's edge.
_GROUND_SEEN_S = 0.5
# The landing's descent starts once the UAV, its braking ramp done, is this slow (m/s), or this
# long (s) after the ramp.  Sent LAND at the egress's 1.4 m/s, the grabber braked 0.7 m on, onto
# the roof that its rangefinder had not yet seen (collaborative_decoys 43).  From 0.25 m/s the
# autopilot stops within 0.1 m; a second after the ramp it has settled, which also bounds the
# wait where the velocity estimate is noisier than that speed (the degraded preset).
_STOPPED_MPS = 0.25
_BRAKE_S = 1.0
# The return to the take-off spot is over within this distance of it (m, horizontal, estimated):
# the spot was clear ground for the whole airframe, and the gnss preset's drift since the take-off
# is under a metre.
_HOME_REACHED_M = 1.0
# The thrust axis's least up component for the acceleration a tilt gives (cos 60 deg): tipped
# further, the vehicle is no longer flying its commands.
_LEVEL_AXIS_MIN_Z = 0.5
# The downward rangefinder measures along the body's -z axis: its height is the range times the
# axis's up component, as ArduCopter's surface tracking has it (sensors.cpp, read_rangefinder).
# Tipped past 45 deg (ArduCopter's 0.707 there) the beam's spot is farther off than the airframe's
# footprint and no height is taken.  Uncorrected, the transit's 32 deg tilt read the ground 1.8 m
# too far, the followed ground sank 1.4 m below the true one, and the true ground read as a roof
# from then on: the landing's way out flew 10 s away from it and came down on the real roof
# (collaborative_decoys 125).
_RANGEFINDER_MIN_AXIS_Z = 0.707


class Agent:
    """Base of the role agents.  :meth:`tick` runs at the control rate: it polls the cameras
    (each at its own rate) and, at the guidance rate, reads messages and calls :meth:`step`."""

    State: type[enum.Enum]

    def __init__(self, cfg: UavConfig, vehicle: Vehicle, cameras: dict[str, BallCamera],
                 bus: MessageBus, knowledge: TargetKnowledge, guidance_rate_hz: float) -> None:
        self.cfg = cfg
        self.name = cfg.name
        self.vehicle = vehicle
        self.cameras = cameras
        self.bus = bus
        self.know = knowledge
        self.dt = 1.0 / guidance_rate_hz
        self.perception = BallPerception(knowledge.ball_diameter_m, lowest_ball_m=knowledge.lowest_ball_m)
        # Where the ground is under this UAV (m, world z as estimated): its height less the
        # rangefinder's where that sees the ground (None before the first reading).
        self._ground_z_W: float | None = None
        # The rangefinder's last surface (m, estimate's frame) and whether it is an object's top.
        self._surface_z_W: float | None = None
        self._over_object = False
        self.bus.register(self.name)
        self._next_guidance = 0.0
        self.last_command: BodyVelocityCommand | None = None
        self.ball_ff = BallFeedForward()
        self.camera_failures = 0
        self.peers = PeerTable(cfg.separation)
        self._next_broadcast = 0.0
        self._broadcast_seq = 0
        self.state = None
        self.state_since = 0.0
        self.log: list[tuple[float, str]] = []
        self._take_off_sent = False
        # Since when the rangefinder has seen the ground below (s; None: a roof or a box now).
        self._ground_seen_since: float | None = -math.inf
        # When the landing began to brake over clear ground (s) and the level velocity it braked
        # from (m/s, world); None: not yet.
        self._braking: tuple[float, np.ndarray] | None = None
        # Where this UAV's mission began (m, world, estimated): the take-off spot.
        self.home: np.ndarray | None = None
        # The level velocity the return to it commanded last (m/s, world); None: not returning.
        self._home_cmd: np.ndarray | None = None
        # When the landing stopped going home and began to look for a clear way down (s).
        self._landing_from: float | None = None
        # The landing's look at its footprint under way, how many have been flown, and where
        # they saw objects (m, world).
        self._survey: LandingSurvey | None = None
        self._surveys = 0
        self._objects_seen: list[np.ndarray] = []

    def take_off_once(self, altitude_m: float) -> None:
        """Arm and take off, the first time only: the states that wait on the climb call it
        every step."""
        if not self._take_off_sent:
            self.vehicle.arm_and_takeoff(altitude_m)
            self._take_off_sent = True

    def tick(self, t: float) -> None:
        for cam in self.cameras.values():
            obs = cam.observe(t)
            if obs is not None:
                view = self.perception.ingest(obs, self._ground_z_W or 0.0)
                # Only sightings the world filter took: a disputed one may be a decoy's.
                if view.seen and view.fused:
                    self.ball_ff.observe(obs.t, view.estimate.p_W, view.estimate.cov_W, self.perception.world)
        if t + 1e-9 >= self._next_guidance:
            if t - self._next_guidance > self.dt:
                # Behind by more than a step (an onboard clock that starts at the computer's
                # time, a stalled process): one step now, not the missed ones back to back.
                self._next_guidance = t
            self._next_guidance += self.dt
            st = self.vehicle.state()
            self.ball_ff.own_state(st)
            self._follow_ground(st)
            if self.home is None:
                self.home = np.array(st.p_W, float)
            self.begin_step(t)
            for msg in self.bus.receive(t, self.name):
                if isinstance(msg, PeerState):
                    self.peers.ingest(msg)
                else:
                    self.on_message(t, msg)
            self.step(t)
            self._broadcast(t)

    def _broadcast(self, t: float) -> None:
        """Our own estimated state to the other UAVs, at the configured rate."""
        sep = self.cfg.separation
        if not sep.enabled or t + 1e-9 < self._next_broadcast:
            return
        self._next_broadcast = t + 1.0 / sep.broadcast_rate_hz
        st = self.vehicle.state()
        self._broadcast_seq += 1
        self.bus.send(t, self.name, PeerState(t, self.name, st.p_W, st.v_W, self.right_of_way,
                                              self._broadcast_seq))

    # ------------------------------------------------------------------------- for subclasses
    def begin_step(self, t: float) -> None:
        """A guidance step begins: the cameras' frames of this tick are in, the messages
        not yet."""

    def on_message(self, t: float, msg: object) -> None:
        """Handle one delivered message."""

    def step(self, t: float) -> None:
        raise NotImplementedError

    @property
    def done(self) -> bool:
        raise NotImplementedError

    @property
    def right_of_way(self) -> bool:
        """This UAV keeps its course and the others give way to it (see the separation guard)."""
        return False

    def low_passed_ball_velocity(self, t: float, v_W: np.ndarray, tau_s: float, own_view: bool = True) -> np.ndarray:
        """The ball velocity to feed forward at time t, in the velocity loop's frame, low-passed
        with time constant ``tau_s``: our own cameras' while they see the ball, else ``v_W``
        (the world filter's) (:mod:`aircatch.guidance.ball_feedforward`)."""
        return self.ball_ff.velocity(t, v_W, tau_s, self.dt, own_view)

    def set_state(self, t: float, state: enum.Enum, why: str = "") -> None:
        if state != self.state:
            self.state, self.state_since = state, t
            self.log.append((t, f"{state.value}{': ' + why if why else ''}"))

    def send(self, cmd: BodyVelocityCommand) -> None:
        """Send a velocity command inside the guidance limits, kept apart from the other UAVs,
        never one that sinks below the guidance floor."""
        g = self.cfg.guidance
        v = np.array(cmd.v_B, dtype=float)
        # Whatever the guidance computed, the command stays inside the guidance limits.
        h = math.hypot(v[0], v[1])
        if h > g.max_speed_mps:
            v[:2] *= g.max_speed_mps / h
        v[2] = min(max(v[2], -g.max_climb_mps), g.max_climb_mps)
        # After the limits, so that they cannot cut the guard's push (which may add up to
        # max_push_mps to them); before the floor, which holds whatever the guard wants.
        st = self.vehicle.state()
        v = self._keep_apart(cmd.t, st, v)
        if v[2] < 0.0 and self._height_above_ground(st) < g.min_altitude_m:
            v[2] = 0.5
        cmd = BodyVelocityCommand(cmd.t, v, cmd.yaw_rate)
        self.vehicle.send_body_velocity(cmd)
        self.last_command = cmd

    def send_position(self, cmd: PositionCommand) -> None:
        """Fly to a position, unless the guard would change how we fly now (our estimated
        velocity closes on a peer faster than its braking curve allows, or we are inside the
        guard distance) or a thing to keep off (:meth:`keep_off`) is near enough for the guard's
        curve to hold the guidance's top speed (:meth:`_near_keep_off`): then as the velocity
        the autopilot's position loop would ask for (P on the position and heading errors),
        filtered by the guard like any velocity command.  Near a thing to keep off the guard
        must shape the flight from the start: taking over only once the closing broke its
        braking curve, it met a vehicle still accelerating at the position loop's 4 m/s^2,
        which its jerk limit carried 2-3 m/s past the guard's command (collaborative_windy
        181: 7 m/s of closing on the ball 8 m out, knocked off).
        Never below the guidance floor over the ground beneath us: a goal taken from a wrong
        ball estimate (moving trial 32: 4 m under the ground) must not fly the UAV into it."""
        st = self.vehicle.state()
        height = self._height_above_ground(st)
        ground = st.p_W[2] - height if math.isfinite(height) else 0.0
        floor = ground + self.cfg.guidance.min_altitude_m
        if cmd.p_W[2] < floor:
            cmd = PositionCommand(cmd.t, np.array([cmd.p_W[0], cmd.p_W[1], floor]), cmd.yaw)
        if not self._near_keep_off(cmd.t, st.p_W) and not self.guard_acts(cmd.t, st, st.v_W):
            self.vehicle.send_position(cmd)
            return
        ap = self.cfg.autopilot
        e = cmd.p_W - st.p_W
        v_W = np.array([ap.pos_xy_p * e[0], ap.pos_xy_p * e[1], ap.pos_z_p * e[2]])
        wmax = math.radians(self.cfg.guidance.max_yaw_rate_deg_s)
        yaw_rate = 0.0 if cmd.yaw is None else \
            max(-wmax, min(wmax, ap.yaw_p * math.remainder(cmd.yaw - st.yaw, 2 * math.pi)))
        c, s = math.cos(st.yaw), math.sin(st.yaw)
        self.send(BodyVelocityCommand(cmd.t, np.array([c * v_W[0] + s * v_W[1], -s * v_W[0] + c * v_W[1], v_W[2]]),
                                      yaw_rate))

    def landing_way_out(self, t: float, st: VehicleState, brake_mps2: float,
                        track: tuple[np.ndarray, np.ndarray] | None = None,
                        track_clearance_m: float = 0.0) -> np.ndarray | None:
        """The level world velocity (m/s) to fly before the descent, None once it may start.
        The descent is the autopilot's, which no guard filters: out of the columns of
        :func:`landing_escape` (the peers', the target's ``track``, an object the rangefinder
        sees below) at the guard's push speed, then to a stop over clear ground, since LAND
        comes down where the vehicle stops, not where it is sent.  The stop is a ramp of
        ``brake_mps2``: told to stop at once from the target's 1.4 m/s, the grabber pitched up
        27 deg, its velocity loop overshot to 1.6 m/s backwards, and it came down on the roof
        it had just left (collaborative_decoys 65)."""
        push = self._landing_push(t, st, track, track_clearance_m, objects=True)
        if push is not None:
            self._braking = None
            return push
        if self._braking is None:
            self._braking = (t, np.array([st.v_W[0], st.v_W[1], 0.0]))
        t0, v0 = self._braking
        speed0 = math.hypot(v0[0], v0[1])
        left = speed0 - brake_mps2 * (t - t0)
        if left > 0.0:
            return v0 * (left / speed0)
        if math.hypot(st.v_W[0], st.v_W[1]) > _STOPPED_MPS and -left < brake_mps2 * _BRAKE_S:
            return np.zeros(3)
        return None

    def _landing_push(self, t: float, st: VehicleState, track: tuple[np.ndarray, np.ndarray] | None,
                      track_clearance_m: float, objects: bool) -> np.ndarray | None:
        """The push out of :func:`landing_escape`'s columns (m/s, world), None where clear; with
        ``objects``, the scene's objects count too: the one under us now and those the landing's
        surveys saw."""
        sep, lc = self.cfg.separation, self.cfg.landing
        peers = [q.p_W for q in self.peers.predictions(t)] if sep.enabled else []
        away = landing_escape(st.p_W, st.yaw, peers, sep.guard_distance_m, track, track_clearance_m,
                              self._ground_below(t, st) if objects else True,
                              self._objects_seen if objects else [], lc.survey_radius_m + lc.clearance_margin_m)
        return None if away is None else sep.max_push_mps * away

    def return_and_land(self, t: float, st: VehicleState, brake_mps2: float, home_speed_mps: float | None,
                        way_out_timeout_s: float, climb_mps: float = 0.0,
                        track: tuple[np.ndarray, np.ndarray] | None = None,
                        track_clearance_m: float = 0.0, survey: bool | None = True) -> bool:
        """One step of the way down at the mission's end; True once LAND has been sent.  Back
        over the take-off spot first (:meth:`home_velocity`, climbing at ``climb_mps``) unless
        ``home_speed_mps`` is None (not asked for, or its time is up), then level out of the
        columns that the descent must not come down in (:meth:`landing_way_out`) for at most
        ``way_out_timeout_s``, then a look at the footprint (:mod:`aircatch.mission.landing_survey`):
        an object seen there sends the UAV out of the way again, and at most
        ``landing.max_surveys`` looks later it lands.  Without ``survey`` (the spot too near
        something the look must not fly into) it lands once out of the way; with ``survey``
        None (that something leaving) it holds there."""
        if self._landing_from is None:
            v_home = None if home_speed_mps is None else self.home_velocity(st, brake_mps2, home_speed_mps)
            if v_home is not None:
                self.move_level(t, st, v_home, climb_mps)
                return False
            self._landing_from = t
        lc = self.cfg.landing
        if self._survey is not None:
            # Round the spot the rangefinder passes over whatever is near: the survey takes
            # note of it; a peer or the target's track still sends the UAV out of the way first.
            push = self._landing_push(t, st, track, track_clearance_m, objects=False)
            if push is not None:
                self._survey = None
                self.move_level(t, st, push)
                return False
        else:
            v_out = self.landing_way_out(t, st, brake_mps2, track, track_clearance_m)
            if v_out is not None and t - self._landing_from <= way_out_timeout_s:
                self.move_level(t, st, v_out)
                return False
            wanted = v_out is None and lc.survey_radius_m > 0.0 and self._surveys < lc.max_surveys
            if wanted and survey is None:
                self.move_level(t, st, np.zeros(3))
                return False
            if wanted and survey:
                self._survey = LandingSurvey(lc, st.p_W, st.yaw, t, brake_mps2, self.dt, st.v_W)
        if self._survey is not None:
            self._survey.note(st.p_W, self._object_below(st))
            v = self._survey.velocity(t, st.p_W)
            if v is not None:
                self.move_level(t, st, v)
                return False
            self._surveys += 1
            seen, self._survey = self._survey.objects, None
            if seen:
                # Out of the way of what it saw, on a way out of its own time.
                self._objects_seen += seen
                self._landing_from = t
                self._braking = None
                return False
        self.vehicle.land()
        return True

    def home_velocity(self, st: VehicleState, accel_mps2: float, speed_mps: float) -> np.ndarray | None:
        """The level world velocity (m/s) back over the take-off spot, None once there and
        stopped.  A landing beside the scene's objects is one the downward rangefinder cannot
        judge (collaborative_decoys: the tracker's legs on the 0.5 m box, the grabber's on the
        roof's edge), and the spot the UAV took off from is ground it stood on.  At most
        ``speed_mps``, the command changing by no more than ``accel_mps2`` from the velocity the
        UAV flew when the return began, and arriving on the braking curve sqrt(a d) of the
        separation guard (the grabber's ball stays in its basket at the egress's braking)."""
        d = self.home - st.p_W
        d[2] = 0.0
        dist = float(np.linalg.norm(d))
        if dist < _HOME_REACHED_M and math.hypot(st.v_W[0], st.v_W[1]) < _STOPPED_MPS:
            self._home_cmd = None
            return None
        if self._home_cmd is None:
            self._home_cmd = np.array([st.v_W[0], st.v_W[1], 0.0])
        want = d / dist * min(speed_mps, math.sqrt(accel_mps2 * dist)) if dist > 0.0 else np.zeros(3)
        step = want - self._home_cmd
        n = float(np.linalg.norm(step))
        if n > accel_mps2 * self.dt:
            step *= accel_mps2 * self.dt / n
        self._home_cmd = self._home_cmd + step
        return self._home_cmd.copy()

    def climbing_to(self, cmd: BodyVelocityCommand, z: float, floor_z: float) -> BodyVelocityCommand:
        """``cmd`` with its climb rate raised, where it is lower, to that which approaches the
        height ``floor_z`` from ``z`` (m, world) at the autopilot's altitude gain (ArduCopter
        PSC_POSZ_P), so that a floor is approached and held as a position target would be."""
        v_up_min = self.cfg.autopilot.pos_z_p * (floor_z - z)
        if cmd.v_B[2] >= v_up_min:
            return cmd
        return BodyVelocityCommand(cmd.t, np.array([cmd.v_B[0], cmd.v_B[1], v_up_min]), cmd.yaw_rate)

    def move_level(self, t: float, st: VehicleState, v: np.ndarray, climb_mps: float = 0.0) -> None:
        """Fly the level world velocity ``v`` (m/s; its vertical part is ignored), climbing at
        ``climb_mps``."""
        c, s = math.cos(st.yaw), math.sin(st.yaw)
        self.send(BodyVelocityCommand(t, np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1], climb_mps]), 0.0))

    def _ground_below(self, t: float, st: VehicleState) -> bool:
        """Whether the way down is clear of the scene's objects: the rangefinder has seen the
        ground (no object's edge stepped up since it last stepped down: ``_EDGE_STEP_M``) for
        ``_GROUND_SEEN_S`` since it last saw an object there.  Without a reading (out of range,
        none fitted) there is nothing to tell, and the way counts as clear."""
        if self._object_below(st):
            self._ground_seen_since = None
            return False
        if self._ground_seen_since is None:
            self._ground_seen_since = t
        return t - self._ground_seen_since >= _GROUND_SEEN_S

    def _follow_ground(self, st: VehicleState) -> None:
        """Follow the ground's height in the estimate's frame on the readings that see it (the
        first is the ground the UAV stands on before its take-off), and whether an object's
        edge (``_EDGE_STEP_M``) has put the UAV over a roof or a box."""
        height = self._height_above_ground(st)
        if not math.isfinite(height):
            return
        z = st.p_W[2] - height
        if self._surface_z_W is not None:
            step = z - self._surface_z_W
            if step > _EDGE_STEP_M:
                self._over_object = True
            elif step < -_EDGE_STEP_M or (self._over_object and z - self._ground_z_W < _EDGE_STEP_M):
                self._over_object = False
        self._surface_z_W = z
        if not self._over_object:
            self._ground_z_W = z

    def _object_below(self, st: VehicleState) -> bool:
        """The rangefinder sees something standing on the ground under this UAV (a roof, a box)."""
        return self._over_object and math.isfinite(self._height_above_ground(st))

    def _height_above_ground(self, st: VehicleState) -> float:
        """The downward rangefinder's vertical height above whatever is under us (m), from its
        range and the estimated attitude; inf without a reading or tipped past
        ``_RANGEFINDER_MIN_AXIS_Z``."""
        lidar = self.vehicle.lidar_altitude()
        up = quat_to_matrix(st.q_WB)[2, 2]
        if not math.isfinite(lidar) or up < _RANGEFINDER_MIN_AXIS_Z:
            return math.inf
        return lidar * up

    def keep_off(self, t: float) -> tuple[list[PeerPrediction], SeparationConfig] | None:
        """Things other than our peers that this UAV closes on no faster than it can brake, in
        the horizontal plane (:func:`guard_velocity`'s ``level_only``), with the guard's settings
        for them; none here."""
        return None

    def _near_keep_off(self, t: float, p_W: np.ndarray) -> bool:
        """A thing to keep off is closer (horizontally) than the distance at which its guard's
        braking curve allows the guidance's top speed: from there on a flight at the
        autopilot's own speed would be on the curve's wrong side before the guard acts."""
        off = self.keep_off(t)
        if off is None:
            return False
        things, cfg = off
        reach = cfg.guard_distance_m + self.cfg.guidance.max_speed_mps ** 2 / cfg.braking_decel_mps2
        return any(math.hypot(q.p_W[0] - p_W[0], q.p_W[1] - p_W[1]) < reach for q in things)

    def guard_acts(self, t: float, st: VehicleState, v_W: np.ndarray) -> bool:
        """Would the separation guard change the world velocity ``v_W`` of a UAV in state ``st``?"""
        return not np.array_equal(self._guarded(t, st, v_W), v_W)

    def _guarded(self, t: float, st: VehicleState, v_W: np.ndarray) -> np.ndarray:
        """The world velocity ``v_W`` filtered against the peers, then against :meth:`keep_off`'s
        things, which keep their course whatever we do."""
        v = v_W
        peers = self.peers.predictions(t) if self.cfg.separation.enabled else []
        off = self.keep_off(t)
        if not peers and off is None:
            return v
        p_W, a_W, jerk = st.p_W, self._level_acceleration(st), self.cfg.autopilot.jerk_xy_max_mps3
        if peers:
            v = guard_velocity(v, p_W, peers, self.cfg.separation, self.right_of_way, a_W=a_W, jerk_mps3=jerk)
        if off is not None:
            things, cfg = off
            v = guard_velocity(v, p_W, things, cfg, right_of_way=False, level_only=True, a_W=a_W, jerk_mps3=jerk)
        return v

    @staticmethod
    def _level_acceleration(st: VehicleState) -> np.ndarray:
        """The vehicle's own horizontal acceleration (m/s^2, world) from its tilt: a multirotor
        accelerates along its thrust's level part, g tan(tilt) (drag takes a little of it in
        fast flight, which errs on the safe side here)."""
        b3 = quat_to_matrix(st.q_WB)[:, 2]
        if b3[2] <= _LEVEL_AXIS_MIN_Z:
            return np.zeros(3)
        return np.array([G * b3[0] / b3[2], G * b3[1] / b3[2], 0.0])

    def _keep_apart(self, t: float, st: VehicleState, v_H: np.ndarray) -> np.ndarray:
        """The heading-frame velocity ``v_H`` filtered by the separation guard."""
        c, s = math.cos(st.yaw), math.sin(st.yaw)
        v_W = np.array([c * v_H[0] - s * v_H[1], s * v_H[0] + c * v_H[1], v_H[2]])
        g = self._guarded(t, st, v_W)
        if np.array_equal(g, v_W):
            return v_H  # untouched: not even the rounding of two rotations
        return np.array([c * g[0] + s * g[1], -s * g[0] + c * g[1], g[2]])


def image_target(view: CameraView) -> ImageTarget:
    """The guidance input of a camera's track and estimate."""
    tr, est = view.track, view.estimate
    return ImageTarget(u=tr.u, v=tr.v, du=tr.du, dv=tr.dv, range_m=est.range_m,
                       range_rate_mps=est.range_rate_mps)

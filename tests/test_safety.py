"""The safety layer: limits clamped on every command, and each failsafe (lost camera, lost comms,
lost autopilot link: hold, then land; recovery; operator abort; pilot override)."""

import math

import numpy as np
import pytest

from aircatch.geometry.rotations import yaw_to_quat
from aircatch.messages import BodyVelocityCommand, PositionCommand, VehicleState
from aircatch.vehicle.interface import FlightMode, Vehicle
from aircatch.vehicle.mavlink_config import SafetyConfig
from aircatch.vehicle.safety import SafetyState, SafeVehicle


class Recorder(Vehicle):
    """A vehicle that records calls and flies nowhere."""

    name = "uav"

    def __init__(self, p=(0.0, 0.0, 6.0), yaw=0.0, mode=FlightMode.HOLD) -> None:
        self.p, self.yaw, self._mode = np.array(p, float), yaw, mode
        self.calls: list[tuple[str, object]] = []

    def state(self):
        return VehicleState(0.0, self.p.copy(), np.zeros(3), yaw_to_quat(self.yaw), np.zeros(3))

    def mode(self):
        return self._mode

    def arm_and_takeoff(self, altitude_m):
        self.calls.append(("takeoff", altitude_m))

    def send_body_velocity(self, cmd):
        self.calls.append(("velocity", cmd))

    def send_position(self, cmd):
        self.calls.append(("position", cmd))

    def hold(self):
        self.calls.append(("hold", None))

    def land(self):
        self.calls.append(("land", None))
        self._mode = FlightMode.LAND

    def rtl(self):
        self.calls.append(("rtl", None))
        self._mode = FlightMode.LAND

    def lidar_altitude(self):
        return self.p[2]

    def kinds(self):
        return [k for k, _ in self.calls]


def _safe(inner=None, target=None, **cfg):
    inner = inner or Recorder()
    c = SafetyConfig(**{"max_speed_xy_mps": 4.0, "max_speed_z_mps": 1.5, "max_yaw_rate_deg_s": 45.0,
                        "min_altitude_m": 1.5, "max_altitude_m": 15.0, "fence_lookahead_s": 1.0,
                        "camera_timeout_s": 1.0, "comms_timeout_s": 5.0, "link_timeout_s": 3.0,
                        "land_after_s": 10.0, **cfg})
    return SafeVehicle(inner, c, (-40, -25, 0), (40, 25, 18), target_position=lambda: target), inner


def _vel(f=0.0, l=0.0, u=0.0, r=0.0):
    return BodyVelocityCommand(0.0, np.array([f, l, u]), r)


# ---------------------------------------------------------------------------------- limits
def test_speed_and_yaw_rate_are_clipped():
    s, inner = _safe()
    s.send_body_velocity(_vel(6.0, 8.0, 3.0, math.radians(90)))
    cmd = inner.calls[-1][1]
    assert np.hypot(*cmd.v_B[:2]) == pytest.approx(4.0)
    assert cmd.v_B[0] / cmd.v_B[1] == pytest.approx(6.0 / 8.0)  # direction kept
    assert cmd.v_B[2] == pytest.approx(1.5)
    assert cmd.yaw_rate == pytest.approx(math.radians(45))
    s.send_body_velocity(_vel(1.0, 0.0, 0.0, 0.1))
    assert np.allclose(inner.calls[-1][1].v_B, [1.0, 0.0, 0.0])  # within limits: unchanged


def test_geofence_stops_at_the_boundary_in_the_heading_frame():
    # 1.5 m from the east fence, facing east: forward 3 m/s would cross it in 1 s.
    s, inner = _safe(Recorder(p=(38.5, 0.0, 6.0), yaw=0.0))
    s.send_body_velocity(_vel(3.0, 1.0))
    v = inner.calls[-1][1].v_B
    assert v[0] == pytest.approx(1.5) and v[1] == pytest.approx(1.0)
    # Facing north, "left" is west: away from the east fence, untouched.
    s, inner = _safe(Recorder(p=(38.5, 0.0, 6.0), yaw=math.pi / 2))
    s.send_body_velocity(_vel(0.0, 3.0))
    assert np.allclose(inner.calls[-1][1].v_B, [0.0, 3.0, 0.0])
    # Outside already: no outward component at all.
    s, inner = _safe(Recorder(p=(41.0, 0.0, 6.0)))
    s.send_body_velocity(_vel(2.0))
    assert inner.calls[-1][1].v_B[0] == pytest.approx(0.0)


def test_altitude_band():
    s, inner = _safe(Recorder(p=(0.0, 0.0, 1.8)))
    s.send_body_velocity(_vel(u=-1.0))
    assert inner.calls[-1][1].v_B[2] == pytest.approx(-0.3)  # stops at 1.5 m
    s, inner = _safe(Recorder(p=(0.0, 0.0, 14.9)))
    s.send_body_velocity(_vel(u=1.0))
    assert inner.calls[-1][1].v_B[2] == pytest.approx(0.1)
    s.send_position(PositionCommand(0.0, np.array([100.0, -100.0, 30.0]), 1.0))
    assert np.allclose(inner.calls[-1][1].p_W, [40.0, -25.0, 15.0]) and inner.calls[-1][1].yaw == 1.0
    s.arm_and_takeoff(40.0)
    assert inner.calls[-1] == ("takeoff", pytest.approx(15.0 - 14.9))


def test_target_clearance():
    # Target drone 2 m ahead: surface clearance 2 - 0.36 - 0.28 = 1.36 m; minimum 0.4 m.
    target = np.array([2.0, 0.0, 6.0])
    s, inner = _safe(target=target)
    s.send_body_velocity(_vel(3.0, 1.0))
    v = inner.calls[-1][1].v_B
    assert v[0] == pytest.approx(0.96) and v[1] == pytest.approx(1.0)  # sideways is fine
    s.send_body_velocity(_vel(-2.0))
    assert inner.calls[-1][1].v_B[0] == pytest.approx(-2.0)  # away is fine
    s.send_position(PositionCommand(0.0, np.array([2.3, 0.0, 6.0]), None))
    p = inner.calls[-1][1].p_W
    assert np.linalg.norm(p - target) == pytest.approx(0.4 + 0.36 + 0.28)


# ------------------------------------------------------------------------------- failsafes
@pytest.mark.parametrize("lost", ["camera_age", "comms_age", "link_age"])
def test_each_lost_input_holds_then_lands(lost):
    s, inner = _safe()
    ok = {"camera_age": 0.1, "comms_age": 0.5, "link_age": 0.2}
    assert s.supervise(0.0, **ok) == SafetyState.NORMAL
    s.send_body_velocity(_vel(1.0))
    timeout = {"camera_age": 1.0, "comms_age": 5.0, "link_age": 3.0}[lost]
    assert s.supervise(1.0, **{**ok, lost: timeout * 0.9}) == SafetyState.NORMAL
    assert s.supervise(2.0, **{**ok, lost: timeout + 0.1}) == SafetyState.HOLD
    assert inner.kinds()[-1] == "hold"
    n = len(inner.calls)
    s.send_body_velocity(_vel(1.0))
    s.send_position(PositionCommand(0.0, np.zeros(3) + 5, None))
    assert len(inner.calls) == n and s.dropped == 2  # the mission is cut off
    assert s.supervise(11.9, **{**ok, lost: 99.0}) == SafetyState.HOLD
    assert s.supervise(12.0, **{**ok, lost: 99.0}) == SafetyState.LANDING
    assert inner.kinds()[-1] == "land"
    # latched: the input coming back does not resume the mission
    assert s.supervise(13.0, **ok) == SafetyState.LANDING
    s.send_body_velocity(_vel(1.0))
    assert inner.kinds()[-1] == "land"


@pytest.mark.parametrize("lost", ["camera_age", "comms_age", "link_age"])
def test_a_lost_input_lets_a_landing_go_on(lost):
    """A peer that has landed and ended its run falls silent while this UAV comes down: holding
    would stop the descent (the tracker, landing after the grab, hovered 10 s and the failsafe
    then ended its run in error)."""
    s, inner = _safe()
    ok = {"camera_age": 0.1, "comms_age": 0.5, "link_age": 0.2}
    assert s.supervise(0.0, **ok) == SafetyState.NORMAL
    s.land()
    for t in (2.0, 12.0, 30.0):
        assert s.supervise(t, **{**ok, lost: 99.0}) == SafetyState.NORMAL
    assert inner.kinds() == ["land"]


def test_recovery_before_the_land_timeout_gives_the_mission_back():
    s, inner = _safe()
    s.supervise(0.0, camera_age=5.0)
    assert s.safety_state == SafetyState.HOLD
    assert s.supervise(3.0, camera_age=0.05) == SafetyState.NORMAL
    s.send_body_velocity(_vel(1.0))
    assert inner.kinds()[-1] == "velocity"
    assert any("cleared" in e for _, e in s.events)


def test_lost_input_on_the_ground_holds_the_takeoff_until_it_is_back():
    s, inner = _safe(Recorder(p=(0, 0, 0.4), mode=FlightMode.DISARMED))
    s.supervise(0.0, link_age=10.0)
    assert s.safety_state == SafetyState.NORMAL  # nothing to hold on the ground
    s.arm_and_takeoff(6.0)
    assert inner.calls == []
    s.supervise(1.0, link_age=10.0)
    assert inner.calls == []
    s.supervise(2.0, link_age=0.1)
    assert inner.kinds() == ["takeoff"]
    # an abort cancels a take-off held on the ground
    s, inner = _safe(Recorder(p=(0, 0, 0.4), mode=FlightMode.DISARMED))
    s.supervise(0.0, camera_age=10.0)
    s.arm_and_takeoff(6.0)
    s.abort(1.0)
    s.supervise(2.0, camera_age=0.0)
    assert inner.calls == [] and s.safety_state == SafetyState.ABORTED


def test_unwatched_inputs_never_trigger():
    s, inner = _safe()
    for t in range(30):
        assert s.supervise(float(t), camera_age=None, comms_age=None, link_age=None) == SafetyState.NORMAL
    s2, _ = _safe(camera_timeout_s=None)
    assert s2.supervise(0.0, camera_age=100.0) == SafetyState.NORMAL


@pytest.mark.parametrize("action, call", [("land", "land"), ("rtl", "rtl")])
def test_operator_abort(action, call):
    inner = Recorder()
    s = SafeVehicle(inner, SafetyConfig(), (-40, -25, 0), (40, 25, 18), abort_action=action)
    s.abort(5.0, "test")
    assert inner.kinds() == [call] and s.safety_state == SafetyState.ABORTED
    s.send_body_velocity(_vel(1.0))
    s.arm_and_takeoff(5.0)
    assert inner.kinds() == [call]
    assert s.supervise(6.0, camera_age=0.0) == SafetyState.ABORTED


class ArmRecorder(Recorder):
    """A grabber: its arm's commands are recorded too."""

    def set_arm_extension(self, extension_m):
        self.calls.append(("arm", extension_m))


@pytest.mark.parametrize("how", ["abort", "failsafe"])
def test_the_arm_is_retracted_before_landing(how):
    # Extended, the arm reaches past the landing gear: it comes in before the descent begins.
    s, inner = _safe(ArmRecorder())
    s.set_arm_extension(0.45)
    if how == "abort":
        s.abort(1.0, "test")
    else:
        s.supervise(0.0, camera_age=5.0)
        s.supervise(10.5, camera_age=99.0)
    assert inner.calls[-2:] == [("arm", 0.0), ("land", None)]


def test_pilot_override_stops_all_commands_without_fighting():
    s, inner = _safe()
    assert s.supervise(0.0, pilot_override=True) == SafetyState.PILOT
    s.send_body_velocity(_vel(1.0))
    s.hold()
    s.land()
    assert inner.calls == []


def test_the_autopilots_wind_estimate_reaches_the_mission_through_the_safety_layer():
    safe, inner = _safe()
    assert safe.wind_estimate() is None
    inner.wind_estimate = lambda: np.array([2.0, -1.0, 0.0])
    assert safe.wind_estimate() == pytest.approx([2.0, -1.0, 0.0])

"""`aircatch fly` never leaves a vehicle in the air without a commander: a video feed that ends
in flight is a lost camera (hold, then land), any other end of the run hands the vehicle to the
autopilot's LAND (or RTL), and a UAV without peers flies without a comms key.  Flown against the
``aircatch sitl`` endpoint in-process, and with recording fakes."""

import math
import os
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest
import yaml
from mavlink_fakes import running_sitl

from aircatch.config.models import Role
from aircatch.mission.grabber import GrabberAgent
from aircatch.onboard.runner import OnboardRunner
from aircatch.vehicle.interface import FlightMode
from aircatch.vehicle.mavlink_config import FlyConfig
from aircatch.vehicle.safety import SafetyState

SPEEDUP = 4.0


def _sky_video(path, seconds, fps=30):
    """Frames of an empty grey sky: the camera works, and sees no ball."""
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (320, 240))
    try:
        for _ in range(int(seconds * fps)):
            w.write(np.full((240, 320, 3), 180, np.uint8))
    finally:
        w.release()


def test_a_video_that_ends_in_flight_is_a_lost_camera_and_the_vehicle_lands(make_scenario, tmp_path):
    sc = make_scenario()
    with running_sitl(sc, SPEEDUP) as (srv, port):
        (tmp_path / "scenario.yaml").write_text(yaml.safe_dump(sc.model_dump(mode="json")))
        # Mission seconds: the video lasts 12 s, long enough for the take-off.  No peers and no
        # comms key: a UAV flying alone needs none.
        _sky_video(tmp_path / "sky.mp4", 12.0)
        cfg = FlyConfig.model_validate({
            "scenario": str(tmp_path / "scenario.yaml"), "drone_detector": False, "time_scale": SPEEDUP,
            "max_duration_s": 120.0, "mavlink": {"url": f"udpout:127.0.0.1:{port}", "watchdog_timeout_s": 1.0},
            "safety": {"camera_timeout_s": 1.0, "land_after_s": 3.0}})
        runner = OnboardRunner(cfg, Role.GRABBER, cameras=[f"grabber_body={tmp_path / 'sky.mp4'}"])
        res = runner.run()
        events = [e for _, e in res.safety_events]
        assert res.error is None, res.error
        # It was in the air when the video stopped: take-off done, transit begun.
        assert any(s.startswith("transit") for _, s in res.mission_log), res.mission_log
        assert any("holding (camera_lost)" in e for e in events), events
        assert any("landing" in e for e in events), events
        # The run ended with the vehicle on the ground, not hovering where the video stopped.
        assert runner.vehicle.mode() in (FlightMode.LANDED, FlightMode.DISARMED)
        assert srv.sim.world.body_state("grabber").p[2] < 0.5


def test_a_mission_that_raises_in_flight_lands_the_vehicle_and_the_run_fails(make_scenario, tmp_path,
                                                                            monkeypatch):
    # A bug or an unforeseen input in the mission's tick, once the UAV is in the air: the runner
    # stops ticking the mission, the safety layer lands, and the run reports the error.
    sc = make_scenario()
    raised = []

    def failing_tick(self, t, _tick=GrabberAgent.tick):
        _tick(self, t)
        if any(s.startswith("transit") for _, s in self.log):
            raised.append(t)
            raise ZeroDivisionError("injected")

    monkeypatch.setattr(GrabberAgent, "tick", failing_tick)
    with running_sitl(sc, SPEEDUP) as (srv, port):
        (tmp_path / "scenario.yaml").write_text(yaml.safe_dump(sc.model_dump(mode="json")))
        _sky_video(tmp_path / "sky.mp4", 60.0)
        cfg = FlyConfig.model_validate({
            "scenario": str(tmp_path / "scenario.yaml"), "drone_detector": False, "time_scale": SPEEDUP,
            "max_duration_s": 120.0, "mavlink": {"url": f"udpout:127.0.0.1:{port}", "watchdog_timeout_s": 1.0}})
        runner = OnboardRunner(cfg, Role.GRABBER, cameras=[f"grabber_body={tmp_path / 'sky.mp4'}"])
        res = runner.run()
        assert len(raised) == 1  # not ticked again after it raised
        assert not res.ok and "ZeroDivisionError: injected" in res.error, res.error
        assert any("abort (internal error: ZeroDivisionError)" in e for _, e in res.safety_events), \
            res.safety_events
        assert runner.vehicle.mode() in (FlightMode.LANDED, FlightMode.DISARMED)
        assert srv.sim.world.body_state("grabber").p[2] < 0.5


class _FlyingVehicle:
    """Airborne in GUIDED; records a hand-over."""

    def __init__(self, mode=FlightMode.GUIDED_VELOCITY):
        self._mode, self.handed = mode, []

    def mode(self):
        return self._mode

    def hand_over(self, action):
        self.handed.append(action)
        return True


class _Safe:
    def __init__(self, state):
        self.safety_state, self.retracted = state, 0

    def retract_arm(self):
        self.retracted += 1


@pytest.mark.parametrize("mode, state, action, handed", [
    (FlightMode.GUIDED_VELOCITY, SafetyState.NORMAL, "land", ["land"]),
    (FlightMode.HOLD, SafetyState.HOLD, "rtl", ["rtl"]),
    (FlightMode.LANDED, SafetyState.NORMAL, "land", []),       # on the ground: nothing to hand over
    (FlightMode.GUIDED_VELOCITY, SafetyState.PILOT, "land", []),  # the pilot has it: no mode fight
])
def test_whatever_ends_the_run_a_flying_vehicle_is_handed_to_the_autopilot(make_scenario, tmp_path,
                                                                          mode, state, action, handed):
    (tmp_path / "scenario.yaml").write_text(yaml.safe_dump(make_scenario().model_dump(mode="json")))
    cfg = FlyConfig.model_validate({"scenario": str(tmp_path / "scenario.yaml"), "abort_action": action})
    runner = OnboardRunner(cfg, Role.GRABBER, cameras=["sitl:127.0.0.1:1"])
    runner.vehicle, runner.safe = _FlyingVehicle(mode), _Safe(state)
    runner._hand_over()
    assert runner.vehicle.handed == handed
    assert runner.safe.retracted == len(handed)  # the arm comes in before the descent


def test_peers_without_a_key_stop_the_run_before_the_link_opens(make_scenario, tmp_path, monkeypatch):
    (tmp_path / "scenario.yaml").write_text(yaml.safe_dump(make_scenario().model_dump(mode="json")))
    cfg = FlyConfig.model_validate({"scenario": str(tmp_path / "scenario.yaml"),
                                    "comms": {"peers": ["127.0.0.1:15701"]}})
    runner = OnboardRunner(cfg, Role.GRABBER, cameras=["sitl:127.0.0.1:1"])
    opened = []
    monkeypatch.setattr(runner, "_vehicle", lambda clock: opened.append(clock))
    res = runner.run()
    assert not res.ok and "comms.key" in res.error
    assert opened == []


def test_a_stalled_runner_is_stopped_by_the_autopilot_and_resumes_on_fresh_state(make_scenario, tmp_path):
    # kill -STOP freezes the runner's own watchdog with it: only the autopilot's GUIDED time-out,
    # which the runner sets to 1 s at connect, can stop the vehicle.  The stall is 2.5 mission
    # seconds: past that time-out, short of ArduCopter's default 3 s.
    speedup = 2.0
    sc = make_scenario(target={"pattern": {"type": "hover", "center_m": [6.0, 0.0, 8.0]}})
    with running_sitl(sc, speedup) as (srv, port):
        text = _fly_and_stall(srv, port, sc, speedup, tmp_path)
    assert "GUID_TIMEOUT 3 -> 1" in text
    assert "stalled for" in text and "autopilot_link_lost" not in text, text[-3000:]


def _fly_and_stall(srv, port, sc, speedup, tmp_path):
    """An `aircatch fly` process searching on the spot, stopped for 2.5 mission seconds; its log."""
    (tmp_path / "scenario.yaml").write_text(yaml.safe_dump(sc.model_dump(mode="json")))
    _sky_video(tmp_path / "sky.mp4", 90.0)
    (tmp_path / "fly.yaml").write_text(yaml.safe_dump({
        "scenario": str(tmp_path / "scenario.yaml"), "drone_detector": False, "time_scale": speedup,
        "mavlink": {"url": f"udpout:127.0.0.1:{port}"}}))
    log = open(tmp_path / "fly.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "aircatch", "fly", "--role", "grabber", "--config",
                             str(tmp_path / "fly.yaml"), "--camera", f"grabber_body={tmp_path / 'sky.mp4'}", "-v"],
                            stdout=subprocess.DEVNULL, stderr=log)

    def yaw_rate():
        return abs(math.degrees(srv.sim.world.body_state("grabber").omega[2]))

    try:
        # Nothing in view at the expected spot: the grabber turns on the spot, on velocity commands.
        end = time.monotonic() + 90
        while yaw_rate() < 20.0 and time.monotonic() < end and proc.poll() is None:
            time.sleep(0.05)
        assert yaw_rate() >= 20.0, "the grabber never began its search turn"
        os.kill(proc.pid, signal.SIGSTOP)
        time.sleep(2.5 / speedup)
        turning_at_end_of_stall = yaw_rate()
        os.kill(proc.pid, signal.SIGCONT)
        time.sleep(2.0)
        assert turning_at_end_of_stall < 5.0
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        log.close()
    return (tmp_path / "fly.log").read_text()


def test_the_runner_flies_the_trial_the_simulator_draws_from_the_scenarios_seed(tmp_path):
    # A randomised scenario: the starts (and so the EKF origins) must be the simulator's draw.
    from aircatch.config import load_scenario
    from aircatch.config.randomize import draw_trial

    sc = load_scenario("collaborative").model_copy(update={"seed": 7})
    (tmp_path / "scenario.yaml").write_text(yaml.safe_dump(sc.model_dump(mode="json")))
    cfg = FlyConfig.model_validate({"scenario": str(tmp_path / "scenario.yaml")})
    runner = OnboardRunner(cfg, Role.GRABBER, cameras=["sitl:127.0.0.1:1"])
    drawn = {u.name: u.start_m for u in draw_trial(sc, 7)[0].uavs}
    assert runner.uav.start_m == drawn[runner.uav.name]
    assert runner.uav.start_m != {u.name: u.start_m for u in sc.uavs}[runner.uav.name]

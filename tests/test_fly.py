"""`aircatch fly --dry-run` on a video rendered by the simulator: perception and guidance run on the
frames and the commands printed are the ones the scene calls for."""

import math
import re

import cv2
import numpy as np
import pytest
import yaml

from aircatch.cli import main
from aircatch.config.models import Role
from aircatch.experiments.simulation import Simulation
from aircatch.sensors.camera_pose import CameraMountModel
from aircatch.onboard.runner import parse_camera_args, pick_uav
from aircatch.vehicle.mavlink_config import FlyConfig, load_fly_config
from aircatch.world.cameras import CameraRig


def _render_video(sc, path, seconds=1.2):
    """The grabber hovering, its body camera filmed at 30 Hz; returns the camera's pose."""
    sim = Simulation(sc)
    sim.vehicles["grabber"].arm_and_takeoff(6.3)
    sim.run_for(8.0)
    rig = CameraRig(sim.world)
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30, (640, 480))
    try:
        for _ in range(int(seconds * 30)):
            w.write(cv2.cvtColor(rig.render("grabber_body").image, cv2.COLOR_RGB2BGR))
            for _ in range(round(1 / 30 / sim.dt)):
                sim.step()
        R_WC, p_cam = rig.pose("grabber_body")
    finally:
        w.release()
        rig.close()
    st = sim.vehicles["grabber"].state()
    return st, R_WC, p_cam


def test_dry_run_on_a_rendered_video_prints_sensible_commands(make_scenario, tmp_path, capsys):
    # The ball hangs 8 m ahead, 1.5 m to the left and about half a metre below the camera.
    sc = make_scenario(target={"pattern": {"type": "hover", "center_m": [8.0, 1.5, 8.0]}})
    st, R_WC, p_cam = _render_video(sc, tmp_path / "ball.mp4")
    # The mount model puts the camera where the simulator does.
    mount = CameraMountModel(sc.uavs[0].cameras[0])
    pose = mount.pose(st)
    R, p = pose.R_WC, pose.p_W
    assert np.allclose(R, R_WC, atol=1e-3) and np.allclose(p, p_cam, atol=1e-3)
    (tmp_path / "scenario.yaml").write_text(yaml.safe_dump(sc.model_dump(mode="json")))
    cfg = {"scenario": str(tmp_path / "scenario.yaml"), "drone_detector": False,
           "dry_run": {"position_m": [float(x) for x in st.p_W], "yaw_deg": math.degrees(st.yaw)}}
    (tmp_path / "fly.yaml").write_text(yaml.safe_dump(cfg))
    rc = main(["fly", "--role", "grabber", "--dry-run", "--camera", f"grabber_body={tmp_path / 'ball.mp4'}",
               "--config", str(tmp_path / "fly.yaml")])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "not armed" in out
    vel = [ln for ln in out.splitlines() if " VEL " in ln and "[track_ball]" in ln]
    assert len(vel) >= 10, out
    for ln in vel:
        f, l, u, yaw = (float(x) for x in re.search(
            r"fwd ([-+\d.]+) left ([-+\d.]+) up ([-+\d.]+) m/s yaw\s+([-+\d.]+) deg/s", ln).groups())
        assert f > 0.3  # far: close in
        assert yaw > 2.0  # ball on the left: turn counter-clockwise
        assert u < 0  # ball below the camera's aim: descend
        m = re.search(r"frame (\d+) mask (\d+) vx ([-+\d.]+) vy ([-+\d.]+) vz ([-+\d.]+) yaw_rate ([-+\d.]+)", ln)
        frame, mask, vx, vy, vz, rate = m.groups()
        assert (int(frame), int(mask)) == (9, 1479)
        assert float(vx) == pytest.approx(f, abs=0.011) and float(vz) == pytest.approx(-u, abs=0.011)
        assert float(rate) == pytest.approx(-math.radians(yaw), abs=2e-3)  # MAVLink: clockwise positive


def test_camera_arguments_and_uav_choice(make_scenario):
    sc = make_scenario()
    u = pick_uav(sc, Role.GRABBER, None)
    assert parse_camera_args(["a.mp4"], u, FlyConfig()) == {"grabber_body": "a.mp4"}
    assert parse_camera_args(["sitl:127.0.0.1:5"], u, FlyConfig()) == \
        {"grabber_body": "sitl:127.0.0.1:5", "grabber_ee": "sitl:127.0.0.1:5"}
    assert parse_camera_args(["grabber_ee=/dev/video2", "/dev/video0"], u, FlyConfig()) == \
        {"grabber_ee": "/dev/video2", "grabber_body": "/dev/video0"}
    from aircatch.errors import ScenarioError

    with pytest.raises(ScenarioError, match="no tracker"):
        pick_uav(sc, Role.TRACKER, None)
    with pytest.raises(ScenarioError, match="has cameras"):
        parse_camera_args(["nope=x.mp4"], u, FlyConfig())


def test_fly_config_errors_name_the_field(tmp_path):
    from aircatch.errors import ScenarioError

    p = tmp_path / "bad.yaml"
    p.write_text("safety: {min_altitude_m: 20, max_altitude_m: 10}\nmavlink: {stream_rate_hz: -1}\n")
    with pytest.raises(ScenarioError) as e:
        load_fly_config(p)
    assert "mavlink.stream_rate_hz" in str(e.value) and "min_altitude_m" in str(e.value)
    p.write_text("comms: {key: short}\n")
    with pytest.raises(ScenarioError, match="comms"):
        load_fly_config(p)


@pytest.mark.parametrize("content, says", [
    (b"loop_rate_hz: .inf\n", "field loop_rate_hz"),
    (b"loop_rate_hz: true\n", "field loop_rate_hz"),
    (b"time_scale: 1.0e-9\n", "field time_scale"),
    (b"mavlink: {message_rates_hz: {ATTITUDE: 1.0e+9}}\n", "field mavlink.message_rates_hz.ATTITUDE"),
    (b"cameras: {grabber_body: {calibration: {fx: .inf}}}\n", "field cameras.grabber_body.calibration.fx"),
    (b"cameras: {grabber_body: {calibration: {fx: 1.0e+9}}}\n", "fx (1000000000.0 px) gives a field of view"),
    (b"cameras: {grabber_body: {calibration: {cx: -5}}}\n", "principal point"),
    (b"safety: {fence_margin_m: .inf}\n", "field safety.fence_margin_m"),
    # Finite, but leaving no arena to fly in: the scenario's is 100 m x 60 m x 20 m.
    (b"safety: {fence_margin_m: 40}\n", "safety.fence_margin_m (40.0)"),
    (b"loop_rate_hz: 10\n", "loop_rate_hz (10.0) is below the scenario's sim.guidance_rate_hz"),
    (b"safety: {\xff: 1}\n", "not UTF-8"),
    (b"safety: " + b"[" * 3000 + b"]" * 3000 + b"\n", "nested deeper than"),
])
def test_fly_refuses_a_hostile_config_in_one_line(tmp_path, capsys, content, says):
    p = tmp_path / "fly.yaml"
    p.write_bytes(content)
    rc = main(["fly", "--role", "grabber", "--dry-run", "--camera", str(tmp_path / "none.mp4"), "--config", str(p)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and says in err[0], err


def test_the_runner_flies_the_scenarios_prior_as_the_simulation_does(make_scenario, tmp_path):
    from aircatch.mission.comms import MessageBus
    from aircatch.onboard.runner import OnboardRunner

    sc = make_scenario(uavs=[{"name": "grabber", "role": "grabber", "manipulator": {},
                              "grabber": {"initial_guess_m": [5.0, -2.0, 6.5]},
                              "cameras": [{"name": "grabber_body", "position_m": [0.1, 0.0, 0.2]},
                                          {"name": "grabber_ee", "mount": "end_effector"}]}])
    (tmp_path / "scenario.yaml").write_text(yaml.safe_dump(sc.model_dump(mode="json")))
    runner = OnboardRunner(FlyConfig(scenario=str(tmp_path / "scenario.yaml")), Role.GRABBER,
                           cameras=["sitl:127.0.0.1:1"], dry_run=True)
    bus = runner._bus()
    assert isinstance(bus, MessageBus)
    agent = runner._agent(None, {}, bus)
    assert agent.initial_guess.tolist() == [5.0, -2.0, 6.5]
    # The fly config's own prior wins over the scenario's.
    runner.cfg = FlyConfig(scenario=str(tmp_path / "scenario.yaml"), initial_guess_m=(1.0, 2.0, 3.0))
    assert runner._agent(None, {}, MessageBus(sc.comms, np.random.default_rng(0))).initial_guess.tolist() == [1.0, 2.0, 3.0]

"""Camera poses as the UAV computes them: from its own estimate and its mount as calibrated, in
simulation as in flight; a known attitude or mount error moves the perceived ball by the amount
geometry predicts; latency delays frames but keeps their exposure stamp."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aircatch.geometry.pinhole import intrinsics_from_fovy, sphere_image_circle
from aircatch.geometry.rotations import euler_to_matrix, matrix_to_quat
from aircatch.messages import BallDetection, CameraObservation, VehicleState
from aircatch.perception.ball_perception import BallPerception
from aircatch.sensors.camera_latency import DelayedCamera
from aircatch.sensors.camera_pose import CameraMountModel

RANGE_M = 10.0


def _state(R_WB: np.ndarray, p=(0.0, 0.0, 5.0)) -> VehicleState:
    return VehicleState(t=0.0, p_W=np.array(p, float), v_W=np.zeros(3), q_WB=matrix_to_quat(R_WB),
                        omega_B=np.zeros(3), armed=True)


def _perceived_ball(make_scenario, believed_mount, believed_state) -> tuple[np.ndarray, np.ndarray]:
    """(perceived, true) ball position for a ball 10 m ahead of a level UAV's body camera, the
    detections made by the true camera and posed with what the UAV believes."""
    cam_cfg = make_scenario().uavs[0].cameras[0]
    true_mount = CameraMountModel(cam_cfg)
    true_pose = true_mount.pose(_state(np.eye(3)))
    K = intrinsics_from_fovy(cam_cfg.width, cam_cfg.height, cam_cfg.fovy_deg)
    ball = true_pose.p_W + RANGE_M * true_pose.R_WC[:, 2]
    u, v, d = sphere_image_circle(K, true_pose.R_WC, true_pose.p_W, ball, 0.18)
    pose = believed_mount.pose(believed_state)
    perception = BallPerception(0.18)
    for k in range(15):
        t = k / 30
        det = BallDetection(t, u, v, d, 1.0, False, np.eye(2) * 0.25, 0.3)
        view = perception.ingest(CameraObservation(t, cam_cfg.name, (det,), K, pose.R_WC, pose.p_W,
                                                   R_WB=pose.R_WB, p_WB=pose.p_WB))
    assert view.seen
    return view.estimate.p_W, ball


def test_perfect_knowledge_puts_the_ball_where_it_is(make_scenario):
    cam = make_scenario().uavs[0].cameras[0]
    seen, ball = _perceived_ball(make_scenario, CameraMountModel(cam), _state(np.eye(3)))
    assert np.linalg.norm(seen - ball) < 0.02


@pytest.mark.parametrize("source", ["attitude estimate", "mount calibration"])
def test_a_one_degree_pitch_error_moves_the_ball_by_range_times_its_tangent(make_scenario, source):
    cam = make_scenario().uavs[0].cameras[0]
    err = math.radians(1.0)
    if source == "attitude estimate":
        # The estimate has the nose 1 degree down (+pitch about body y, FLU) while it is level.
        mount, st = CameraMountModel(cam), _state(euler_to_matrix(0.0, err, 0.0))
    else:
        mount = CameraMountModel(cam.model_copy(update={"calibration_error_deg": (0.0, 1.0, 0.0)}))
        st = _state(np.eye(3))
    seen, ball = _perceived_ball(make_scenario, mount, st)
    drop = RANGE_M * math.tan(err)  # 17.5 cm at 10 m
    assert ball[2] - seen[2] == pytest.approx(drop, abs=0.01)
    assert abs(seen[1] - ball[1]) < 0.01


def test_a_yaw_calibration_error_moves_the_ball_sideways(make_scenario):
    cam = make_scenario().uavs[0].cameras[0]
    mount = CameraMountModel(cam.model_copy(update={"calibration_error_deg": (0.0, 0.0, 2.0)}))
    seen, ball = _perceived_ball(make_scenario, mount, _state(np.eye(3)))
    # Believed turned 2 degrees left (+yaw, ENU): the ball is placed to the left.
    assert seen[1] - ball[1] == pytest.approx(RANGE_M * math.tan(math.radians(2.0)), abs=0.01)


def test_simulated_cameras_carry_the_estimated_pose_not_the_true_one(make_scenario):
    from aircatch.experiments.simulation import Simulation
    from aircatch.sensors.camera_model import ModelBallCamera, load_camera_model_params
    from aircatch.world.cameras import CameraRig

    sc = make_scenario()
    uav = sc.uavs[0]
    cams = tuple(c.model_copy(update={"calibration_error_deg": (0.0, 0.0, 3.0)}) if c.name == "grabber_body" else c
                 for c in uav.cameras)
    sc = sc.model_copy(update={"uavs": (uav.model_copy(update={"cameras": cams}),)})
    sim = Simulation(sc)
    rig = CameraRig(sim.world)
    try:
        pose = sim.vehicles["grabber"].camera_poses()["grabber_body"]
        cam = ModelBallCamera(sim.world, rig, "grabber_body", 30.0, load_camera_model_params(kind="body"),
                              np.random.default_rng(0), pose)
        obs = cam.measure(0.0)
        R_true, p_true = rig.pose("grabber_body")
    finally:
        rig.close()
    # Same place (no estimator error here), axes turned by the calibration error about body z.
    assert np.allclose(obs.p_W, p_true, atol=1e-6)
    angle = math.degrees(math.acos(np.clip((np.trace(R_true.T @ obs.R_WC) - 1) / 2, -1, 1)))
    assert angle == pytest.approx(3.0, abs=1e-3)
    assert obs.R_WB is not None and obs.p_WB is not None


class _EveryFrame:
    name = "cam"

    def __init__(self):
        self.next_k = 0

    def observe(self, t):
        if t + 1e-9 < self.next_k / 30:
            return None
        self.next_k += 1
        return CameraObservation(t, "cam", (), intrinsics_from_fovy(640, 480, 43.3), np.eye(3), np.zeros(3))


def test_latency_delivers_each_frame_late_with_its_exposure_stamp():
    cam = DelayedCamera(_EveryFrame(), 0.06)
    out = []
    for k in range(100):  # one second at the 100 Hz control rate
        t = k / 100
        obs = cam.observe(t)
        if obs is not None:
            out.append((t, obs.t))
    # Every frame exposed by 0.93 s (k / 30 for k = 0..27, taken at the next control tick)
    # arrives, in order, 60-70 ms after its exposure.
    assert len(out) == 28
    assert all(0.06 - 1e-9 <= got - shot < 0.07 for got, shot in out)
    assert [shot for _, shot in out] == sorted(shot for _, shot in out)
    with pytest.raises(ValueError):
        DelayedCamera(_EveryFrame(), -0.01)


@pytest.mark.parametrize("below_deg", [0.0, 20.0, 38.0])
def test_a_camera_pitched_down_places_the_ball_at_its_range_anywhere_in_its_image(make_scenario, below_deg):
    # A tracker's camera pitched 20 degrees down (collaborative), the ball 7 m off at the top
    # edge, at the centre and near the bottom edge of its image.  Tracks live in the level
    # virtual camera, where the ball sits further off the axis than in the image it was found
    # in, and its image there is larger: taken at the old size the range came out 9 % long at
    # the centre and 35 % long at the bottom edge, and the tracker flew into the target.
    cam_cfg = make_scenario().uavs[0].cameras[0]
    level = CameraMountModel(cam_cfg).pose(_state(np.eye(3)))
    pitch = math.radians(20.0)
    c, s = math.cos(-pitch), math.sin(-pitch)
    R_WC = level.R_WC @ np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    b = math.radians(below_deg)
    ball = level.p_W + 7.0 * (math.cos(b) * level.R_WC[:, 2] + math.sin(b) * level.R_WC[:, 1])
    K = intrinsics_from_fovy(cam_cfg.width, cam_cfg.height, cam_cfg.fovy_deg)
    u, v, d = sphere_image_circle(K, R_WC, level.p_W, ball, 0.18)
    assert 0.0 < v < cam_cfg.height
    perception = BallPerception(0.18)
    for k in range(15):
        det = BallDetection(k / 30, u, v, d, 1.0, False, np.eye(2) * 0.25, 0.3)
        view = perception.ingest(CameraObservation(k / 30, cam_cfg.name, (det,), K, R_WC, level.p_W,
                                                   R_WB=level.R_WB, p_WB=level.p_WB))
    assert view.seen
    assert view.estimate.range_m == pytest.approx(7.0, rel=0.01)
    assert np.linalg.norm(view.estimate.p_W - ball) < 0.07


def test_the_grabber_takes_the_ring_where_the_basket_has_it(make_scenario):
    # The end-effector camera looks out of the basket pitched by its own pitch_up_deg against the
    # basket's axis, on which the ring lies: a ball at the world's ring centre is on the run-in
    # line at the ring (taken on the optical axis, the ring sat 2.5 cm under its place).
    from aircatch.experiments.mission_run import MissionRun
    from aircatch.messages import BallEstimate
    from aircatch.perception.ball_perception import CameraView

    run = MissionRun(make_scenario(), 0)
    g = run.grabber
    v = run.sim.vehicles[g.name]
    v.arm_and_takeoff(5.0)
    v.set_arm_extension(g.arm_out)
    run.sim.run_for(6.0)
    uav = run.scenario.uavs[0]
    cam = next(c for c in uav.cameras if c.name == g.ee_cam)
    pose = CameraMountModel(cam, uav.manipulator).pose(v.state(), run.sim.world.arm_extension(g.name))
    ring, _ = run.sim.world.ee_pose(g.name)
    assert cam.pitch_up_deg != 0.0
    K = intrinsics_from_fovy(cam.width, cam.height, cam.fovy_deg)
    obs = CameraObservation(run.sim.t, g.ee_cam, (), K, pose.R_WC, pose.p_W, R_WB=pose.R_WB, p_WB=pose.p_WB)
    p_C = pose.R_WC.T @ (ring - pose.p_W)
    est = BallEstimate(run.sim.t, float(np.linalg.norm(p_C)), 0.01, 0.0, p_C, np.eye(3) * 1e-4, ring, np.eye(3) * 1e-4)
    across, along, _, _ = g._ring_offset(CameraView(obs, None, est))
    assert np.linalg.norm(across) < 0.002 and abs(along) < 0.002


def test_a_ball_the_level_virtual_camera_cannot_image_is_dropped_not_a_crash(make_scenario):
    # A camera looking 85 deg down sees a ball 0.6 m off at its image centre; in the level
    # virtual camera that ball lies at the edge of what any image holds.
    cam_cfg = make_scenario().uavs[0].cameras[0]
    level = CameraMountModel(cam_cfg).pose(_state(np.eye(3)))
    c, s = math.cos(math.radians(-85.0)), math.sin(math.radians(-85.0))
    R_WC = level.R_WC @ np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    K = intrinsics_from_fovy(cam_cfg.width, cam_cfg.height, cam_cfg.fovy_deg)
    u, v, d = sphere_image_circle(K, R_WC, level.p_W, level.p_W + 0.6 * R_WC[:, 2], 0.18)
    perception = BallPerception(0.18)
    for k in range(5):
        det = BallDetection(k / 30, u, v, d, 1.0, False, np.eye(2) * 0.25, 0.3)
        view = perception.ingest(CameraObservation(k / 30, cam_cfg.name, (det,), K, R_WC, level.p_W,
                                                   R_WB=level.R_WB, p_WB=level.p_WB))
    assert view.track is None and not perception.world.initialised

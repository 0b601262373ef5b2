"""The fast camera model: geometry (field of view, border, occlusion by the target drone, the
end-effector camera's ring), frame timing, the error draws, misses in bursts, the drone stage,
the parameter set of each kind of camera, the fit and the parameter file."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from aircatch.experiments.synthetic import SyntheticViews
from aircatch.geometry.occlusion import OrientedBox, ray_box_distance, sphere_view
from aircatch.geometry.pinhole import intrinsics_from_fovy, sphere_image_circle
from aircatch.sensors.camera_kind import CameraKind, camera_kind
from aircatch.sensors.camera_model import (DEFAULT_PARAMS_PATH, CameraModelError, CameraModelParams,
                                           ErrorTable, FalsePositiveModel, ModelBallCamera,
                                           load_camera_model_params, read_camera_model_file,
                                           save_camera_model_params)
from aircatch.sensors.camera_model_fit import FrameRecord, fit_camera_model, miss_runs
from aircatch.sensors.camera_pose import CameraPose
from aircatch.sensors.miss_process import MissProcess, transition_probs
from render_helpers import hover_target, look_from

BINS = [2.0, 8.0, 30.0, 200.0]


def table(miss=0.0, sc=0.0, bias=0.0, sd=0.0) -> ErrorTable:
    n = len(BINS) - 1
    return ErrorTable([miss] * n, [sc] * n, [bias] * n, [sd] * n, [0.9] * n, [100] * n)


def params(miss=0.0, sc=0.0, bias=0.0, sd=0.0, fp=FalsePositiveModel(), **kw) -> CameraModelParams:
    """A set with the same values in every bin of both tables (``kw``: the set's other fields)."""
    return CameraModelParams(BINS, table(miss, sc, bias, sd), table(miss, sc, bias, sd), fp, **kw)


@pytest.fixture(scope="module")
def views(request):
    from conftest import scenario

    sv = SyntheticViews(scenario(target={"pattern": {"type": "hover", "center_m": [0.0, 0.0, 8.0]}}),
                        camera="grabber_body")
    request.addfinalizer(sv.close)
    return sv


def camera(sv, p=None, seed=0, name="grabber_body") -> ModelBallCamera:
    return ModelBallCamera(sv.world, sv.rig, name, 30.0, p or params(), np.random.default_rng(seed),
                           lambda t: _true_pose(sv, name))


def _true_pose(sv, name) -> CameraPose:
    """The posed view's own camera pose: these tests are of the detections, not of estimation."""
    R_WC, p_W = sv.rig.pose(name)
    p_WB, R_WB = sv.world.pose(sv.owner)
    return CameraPose(R_WC, p_W, R_WB, p_WB)


def test_ball_in_view_out_of_view_behind_and_cut_by_the_border(views):
    hover_target(views)
    ball = views.world.ball_position()
    cam = camera(views)
    eye = ball + np.array([-10.0, 0.0, 0.0])
    look_from(views, eye, ball, 200.0, 300.0)
    obs = cam.measure(0.0)
    assert len(obs.detections) == 1
    d = obs.detections[0]
    R, p = views.rig.pose("grabber_body")
    u, v, dia = sphere_image_circle(views.K, R, p, ball, 0.18)
    assert d.u == pytest.approx(u) and d.v == pytest.approx(v) and d.diameter_px == pytest.approx(dia)
    # Off the axis the image is larger than on it (605 px * 0.18 m / 10 m).
    assert 1.0 < d.diameter_px / (605 * 0.18 / 10) < 1.05 and not d.border_cut
    assert obs.image is None and obs.intrinsics.width == 640
    # Centre on the right edge: half the ball is in view (allowed); beyond, it is not seen.
    look_from(views, eye, ball, 639.5, 240.0)
    det, = cam.measure(0.0).detections
    assert det.border_cut
    look_from(views, eye, ball, 639.5 + 4.0, 240.0)
    assert cam.measure(0.0).detections == ()
    # Outside the field of view and behind the camera.
    look_from(views, eye, ball, 900.0, 240.0)
    assert cam.measure(0.0).detections == ()
    look_from(views, eye, ball + np.array([-20.0, 0.0, 0.0]), 320.0, 240.0)  # looking away
    assert cam.measure(0.0).detections == ()


def test_the_target_drone_hides_the_ball_seen_from_above(views):
    hover_target(views)
    ball = views.world.ball_position()
    target, _ = views.world.pose("target")
    cam = camera(views)
    # Straight above the drone, looking down along the rod: the drone's body is in the way.
    look_from(views, target + np.array([0.0, 0.0, 6.0]), ball, 320.0, 240.0)
    assert cam.measure(0.0).detections == ()
    # A metre to the side, the line of sight clears the drone.
    look_from(views, target + np.array([1.5, 0.0, 6.0]), ball, 320.0, 240.0)
    assert len(cam.measure(0.0).detections) == 1


def test_the_end_effector_camera_sees_through_its_ring(views):
    hover_target(views)
    ball = views.world.ball_position()
    cam = camera(views, name="grabber_ee")
    R_WC, p_WC = views.rig.pose("grabber_ee")
    # Put the ball 3 m ahead of the end-effector camera by moving the grabber.
    views.pose_camera(*_camera_pose_for(views, "grabber_ee", ball - 3.0 * R_WC[:, 2], R_WC))
    obs = cam.measure(0.0)
    assert len(obs.detections) == 1
    assert obs.detections[0].u == pytest.approx(views.K.cx, abs=1.0)


def _camera_pose_for(sv, name, p_WC_target, R_WC_target):
    """Pose of the rendered camera of ``sv`` that puts camera ``name`` at the given pose (both on
    the same UAV)."""
    R_b, p_b = sv.rig.pose(sv.camera)
    R_n, p_n = sv.rig.pose(name)
    R_bn = R_b.T @ R_n  # camera name in camera sv.camera's axes
    p_bn = R_b.T @ (p_n - p_b)
    R_b_new = R_WC_target @ R_bn.T
    return R_b_new, p_WC_target - R_b_new @ p_bn


def test_frames_come_at_the_camera_rate_from_t_zero(views):
    hover_target(views)
    ball = views.world.ball_position()
    look_from(views, ball + np.array([-8.0, 0.0, 0.0]), ball, 320.0, 240.0)
    cam = camera(views)
    ts = [k * 0.01 for k in range(101)]  # a 100 Hz loop for 1 s
    got = [t for t in ts if cam.observe(t) is not None]
    assert got[0] == 0.0 and len(got) == 31
    assert all(abs(t - k / 30) < 0.0101 for k, t in enumerate(got))


def test_errors_are_drawn_from_the_tables_and_runs_repeat(views):
    hover_target(views)
    ball = views.world.ball_position()
    look_from(views, ball + np.array([-6.0, 0.0, 0.0]), ball, 320.0, 240.0)
    u, v, _ = views.rig.project("grabber_body", ball)
    truth = views.truth.ball_view("grabber_body")
    p = params(miss=0.25, sc=0.4, bias=0.3, sd=0.2)
    cam = camera(views, p, seed=3)
    dets = [cam.measure(0.0).detections for _ in range(4000)]
    hits = [d[0] for d in dets if d]
    assert len(hits) / len(dets) == pytest.approx(0.75, abs=0.03)
    du = np.array([h.u for h in hits]) - truth.u
    dd = np.array([h.diameter_px for h in hits]) - truth.d
    assert np.std(du) == pytest.approx(0.4, rel=0.08) and abs(np.mean(du)) < 0.03
    assert np.mean(dd) == pytest.approx(0.3, abs=0.02) and np.std(dd) == pytest.approx(0.2, rel=0.08)
    assert hits[0].cov_uv[0, 0] == pytest.approx(0.4 ** 2 + 0.25 ** 2)
    a = [cam2.measure(0.0).detections for cam2 in [camera(views, p, seed=9)] for _ in range(20)]
    b = [cam2.measure(0.0).detections for cam2 in [camera(views, p, seed=9)] for _ in range(20)]
    assert [[x.u for x in f] for f in a] == [[x.u for x in f] for f in b]


def test_false_positives_have_their_rate_and_stay_in_the_image(views):
    fp = FalsePositiveModel(rate_per_frame=0.5, grid=(2, 1), cell_prob=[1.0, 0.0],
                            log_diameter_mean=math.log(10.0), log_diameter_sigma=0.2, score=0.8, n=10)
    cam = camera(views, params(fp=fp), seed=1)
    look_from(views, np.array([0.0, -30.0, 5.0]), np.array([0.0, -60.0, 5.0]), 320, 240)  # no ball
    frames = [cam.measure(0.0).detections for _ in range(2000)]
    n = np.array([len(f) for f in frames])
    assert n.mean() == pytest.approx(0.5, abs=0.05)
    allf = [d for f in frames for d in f]
    assert all(-0.5 <= d.u <= 319.5 and -0.5 <= d.v <= 479.5 for d in allf)  # the left half only
    assert np.median([d.diameter_px for d in allf]) == pytest.approx(10.0, rel=0.1)


def test_fit_recovers_known_statistics():
    rng = np.random.default_rng(0)
    from aircatch.geometry.occlusion import SphereView
    from aircatch.messages import BallDetection

    recs = []
    for _ in range(3000):
        d = float(np.exp(rng.uniform(np.log(3.0), np.log(100.0))))
        s = SphereView(rng.uniform(50, 590), rng.uniform(50, 430), d, 100.0 / d, 1.0, 1.0, None)
        sig = 0.1 if d >= 8 else 0.5
        dets = []
        if rng.uniform() >= (0.5 if d < 8 else 0.02):
            dets.append(BallDetection(0.0, s.u + rng.normal(0, sig), s.v + rng.normal(0, sig),
                                      d + 0.2 + rng.normal(0, sig), 0.9, False, np.eye(2), 0.1))
        if rng.uniform() < 0.1:
            dets.append(BallDetection(0.0, 600.0, 20.0, 12.0, 0.8, False, np.eye(2), 0.1))
        recs.append(FrameRecord((s,), tuple(dets), 640, 480))
    p = fit_camera_model(recs, [3.0, 8.0, 30.0, 100.0])
    assert p.full.miss_prob[0] == pytest.approx(0.5, abs=0.05)
    assert p.full.miss_prob[2] == pytest.approx(0.02, abs=0.015)
    assert p.full.centre_sigma_px[0] == pytest.approx(0.5, rel=0.12)
    assert p.full.centre_sigma_px[2] == pytest.approx(0.1, rel=0.12)
    assert p.full.diameter_bias_px[1] == pytest.approx(0.2, abs=0.02)
    assert p.full.diameter_sigma_px[2] == pytest.approx(0.1, rel=0.15)
    assert p.false_positives.rate_per_frame == pytest.approx(0.1, abs=0.015)
    assert p.false_positives.cell_prob[3] == max(p.false_positives.cell_prob)  # top-right cell
    # No border-cut ball in the fit: the cut table is the whole-ball one.
    assert p.cut.miss_prob == p.full.miss_prob


def test_parameter_file_round_trip_and_bad_files(tmp_path):
    sets = read_camera_model_file()
    assert set(sets) == {k.value for k in CameraKind} and DEFAULT_PARAMS_PATH.name == "camera_model_params.json"
    packaged = load_camera_model_params(kind="body")
    assert packaged.fit["n_frames"] >= 1000 and packaged.kind == "body"
    # Small balls are missed more often than large ones; a 3 px ball mostly.
    assert packaged.lookup(3.0, False)["miss_prob"] > 0.5 > packaged.lookup(10.0, False)["miss_prob"]
    f = tmp_path / "p.json"
    save_camera_model_params(f, sets)
    again = load_camera_model_params(f, CameraKind.BODY)
    assert again.bins_px == packaged.bins_px and again.fit == packaged.fit
    assert again.burst_frames == pytest.approx(packaged.burst_frames, rel=1e-5)
    assert np.allclose(again.full.centre_sigma_px, packaged.full.centre_sigma_px, rtol=1e-5)
    assert np.allclose(again.false_positives.cell_prob, packaged.false_positives.cell_prob, rtol=1e-5)
    # A file of one set (the format before kinds) still loads, with or without a kind named.
    one = tmp_path / "one.json"
    one.write_text(json.dumps(params().to_dict()))
    assert load_camera_model_params(one).bins_px == BINS
    assert load_camera_model_params(one, "tracker").kind is None
    with pytest.raises(CameraModelError, match="name the camera kind"):
        load_camera_model_params(f)
    two = tmp_path / "two.json"
    save_camera_model_params(two, {"body": sets["body"]})
    with pytest.raises(CameraModelError, match="no parameter set for camera kind 'tracker'"):
        load_camera_model_params(two, "tracker")

    def broken(change, match):
        data = json.loads(f.read_text())
        change(data["kinds"]["body"])
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps(data))
        with pytest.raises(CameraModelError, match=match):
            load_camera_model_params(bad, "body")

    broken(lambda d: d["full"].update(miss_prob=d["full"]["miss_prob"][:-1]), "full.miss_prob has")
    broken(lambda d: d.update(burst_frames=0.5), "burst_frames must be")
    broken(lambda d: d.update(drone_stage_min_width_px=-3.0), "drone_stage_min_width_px must be")
    broken(lambda d: d.update(kind="gimbal"), "kind 'gimbal' is not one of")
    broken(lambda d: d["objects"]["decoy_box"].update(prob=[1.5] * len(d["objects"]["decoy_box"]["prob"])),
           r"objects.decoy_box.prob must lie in \[0, 1\]")
    broken(lambda d: d["objects"]["roof"].update(run_frames=0.0), "objects.roof.run_frames must be")
    broken(lambda d: d["objects"].update(decoy_ball=d["objects"]["roof"]), "objects.decoy_ball: not an object kind")
    broken(lambda d: d["cut"].update(n=[-1] * len(d["cut"]["n"])), "cut.n must be")
    f.write_text("{not json")
    with pytest.raises(CameraModelError, match="cannot read"):
        load_camera_model_params(f)
    with pytest.raises(CameraModelError, match="cannot read"):
        load_camera_model_params(tmp_path / "missing.json")


def test_each_kind_of_camera_gets_its_own_parameter_set():
    from aircatch.config import load_scenario
    from aircatch.experiments.mission_run import MissionRun

    sc = load_scenario("collaborative")
    want = {"grabber_body": CameraKind.BODY, "grabber_ee": CameraKind.END_EFFECTOR, "tracker_cam": CameraKind.TRACKER}
    assert {c: camera_kind(sc, c) for c in want} == want
    run = MissionRun(sc, seed=0)
    try:
        for uav, name in (("grabber", "grabber_body"), ("grabber", "grabber_ee"), ("tracker", "tracker_cam")):
            cam = run.agents[uav].cameras[name].camera
            assert isinstance(cam, ModelBallCamera) and cam.kind == want[name]
            assert cam.params.kind == want[name].value
            assert cam.params.bins_px == load_camera_model_params(kind=want[name]).bins_px
    finally:
        run.close()
    ee, tracker = load_camera_model_params(kind="end_effector"), load_camera_model_params(kind="tracker")
    # Each set covers its kind's sizes: the end effector's up to 400 px, the tracker's down to 2 px.
    assert ee.bins_px[-1] >= 400 and ee.bins_px[0] <= 40 and tracker.bins_px[0] <= 2.0
    with pytest.raises(CameraModelError, match="grabber_ee is a end_effector camera"):
        ModelBallCamera(run.sim.world, run.rig, "grabber_ee", 30.0, load_camera_model_params(kind="body"),
                        np.random.default_rng(0), lambda t: None)


def test_each_kind_has_balls_in_the_bins_of_the_sizes_it_sees():
    # A 0.18 m ball at f = 622 px: the end effector sees it 40-400 px across (2.8-0.28 m), the
    # body camera 3-110 px (37-1 m), the tracker 2-22 px (56-5 m).
    for kind, (lo, hi) in (("end_effector", (40.0, 400.0)), ("body", (3.0, 110.0)), ("tracker", (2.0, 22.0))):
        p = load_camera_model_params(kind=kind)
        used = [k for k in range(len(p.bins_px) - 1) if p.bins_px[k + 1] > lo and p.bins_px[k] < hi]
        assert p.bins_px[0] <= lo and p.bins_px[-1] >= hi, kind
        assert all(p.full.n[k] > 0 for k in used), (kind, p.full.n)
    # Large balls near the end effector are often cut by the border: that table is fitted there too.
    ee = load_camera_model_params(kind="end_effector")
    assert all(ee.cut.n[k] > 0 for k in range(len(ee.bins_px) - 1) if ee.bins_px[k] >= 110)


def test_the_miss_chain_keeps_the_table_rate_and_the_burst_length():
    rng = np.random.default_rng(4)
    n = 200_000
    for p, burst in ((0.3, 5.0), (0.05, 2.0), (0.9, 3.0)):
        m = MissProcess()
        x = np.array([m.step(p, burst, rng) for _ in range(n)])
        q, r = transition_probs(p, burst)
        # The variance of a two-state chain's mean is p (1 - p) / n (1 + lam) / (1 - lam), lam = 1 - q - r.
        lam = 1 - q - r
        sd = math.sqrt(p * (1 - p) / n * (1 + lam) / (1 - lam))
        assert abs(x.mean() - p) < 4 * sd, (p, burst, x.mean())
        runs = _runs(x)
        # Runs are geometric with mean 1 / r (the burst length unless q is capped, as at p = 0.9).
        mean_run = 1 / r
        assert mean_run == pytest.approx(burst if p < burst / (burst + 1) else p / (1 - p))
        sd_run = math.sqrt(mean_run * (mean_run - 1) / len(runs))
        assert abs(np.mean(runs) - mean_run) < 4 * sd_run + 1e-9, (p, burst, np.mean(runs))
    # Without a burst length each frame is drawn alone: runs of 1 / (1 - p) frames.
    m = MissProcess()
    x = np.array([m.step(0.3, None, rng) for _ in range(n)])
    assert np.mean(_runs(x)) == pytest.approx(1 / 0.7, rel=0.03)


def _runs(x: np.ndarray) -> list[int]:
    """Lengths of the runs of True in a boolean sequence."""
    out, k = [], 0
    for v in x:
        if v:
            k += 1
        elif k:
            out.append(k)
            k = 0
    return out


def test_the_model_camera_misses_in_bursts_at_the_table_rate(views):
    hover_target(views)
    ball = views.world.ball_position()
    look_from(views, ball + np.array([-8.0, 0.0, 0.0]), ball, 320.0, 240.0)
    p = params(miss=0.3, burst_frames=6.0)
    n = 6000
    frames = camera_frames(views, p, seed=11, n=n)
    x = ~np.array(frames)
    q, r = transition_probs(0.3, 6.0)
    lam = 1 - q - r
    sd = math.sqrt(0.21 / n * (1 + lam) / (1 - lam))
    # Four standard deviations: a seeded draw, and a chance of 6e-5 to fail were it a new one.
    assert abs(x.mean() - 0.3) < 4 * sd
    runs = _runs(x)
    assert abs(np.mean(runs) - 6.0) < 4 * math.sqrt(6.0 * 5.0 / len(runs))
    # The same seed gives the same misses; independent misses give short runs.
    assert camera_frames(views, p, seed=11, n=300) == frames[:300]
    y = ~np.array(camera_frames(views, params(miss=0.3), seed=11, n=2000))
    assert np.mean(_runs(y)) < 2.0
    # The fit reads the burst length back from sequences the model itself made.
    from aircatch.geometry.occlusion import SphereView

    s = SphereView(320.0, 240.0, 20.0, 5.0, 1.0, 1.0, None)
    seq = [FrameRecord((s,), ((_det(s),) if f else ()), 640, 480, ("ball",))
           for f in frames]
    assert miss_runs([seq], p)[0].mean_frames == pytest.approx(6.0, rel=0.2)


def camera_frames(sv, p, seed, n) -> list[bool]:
    """Whether each of ``n`` frames of a model camera (fixed view) detects the ball."""
    cam = camera(sv, p, seed=seed)
    return [bool(cam.measure(k / 30).detections) for k in range(n)]


def _det(s):
    from aircatch.messages import BallDetection

    return BallDetection(0.0, s.u, s.v, s.d, 0.9, False, np.eye(2), 0.1)


@pytest.fixture(scope="module")
def decoy_scene(request):
    from conftest import scenario

    # A second red ball on a pole 2.5 m beside the target's ball, at its height (6.38 m).
    sc = scenario(target={"pattern": {"type": "hover", "center_m": [0.0, 0.0, 8.0]}},
                  objects=[{"name": "pole_ball", "kind": "decoy_ball", "position_m": [0.0, 2.5, 0.0],
                            "size_m": [0.09, 6.29, 0.1]}])
    sv = SyntheticViews(sc, camera="grabber_body")
    request.addfinalizer(sv.close)
    return sv


def test_red_objects_give_false_detections_and_hide_a_ball_in_front_of_them(make_scenario):
    from aircatch.sensors.camera_model import ObjectFalsePositives

    # A red box 2.5 m beside the ball, then one just behind it.
    box = {"name": "box", "kind": "decoy_box", "size_m": [0.4, 0.4, 0.4]}
    sc = make_scenario(target={"pattern": {"type": "hover", "center_m": [0.0, 0.0, 8.0]}},
                       objects=[{**box, "position_m": [0.0, 2.5, 6.4]}])
    sv = SyntheticViews(sc, camera="grabber_body")
    try:
        hover_target(sv)
        ball = sv.world.ball_position()
        look_from(sv, ball + np.array([-10.0, 1.25, 0.0]), ball + np.array([0.0, 1.25, 0.0]), 320.0, 240.0)
        obj = ObjectFalsePositives([1.0, 1000.0], [1.0], [50], diameter_ratio=0.8, offset_sigma=0.0, score=0.7)
        p = params(objects={"decoy_box": obj})
        (ov,) = sv.truth.object_views("grabber_body")
        dets = camera(sv, p).measure(0.0).detections
        fake = [d for d in dets if d.score == 0.7]
        assert len(dets) == 2 and len(fake) == 1
        assert fake[0].u == pytest.approx(0.5 * (ov.box[0] + ov.box[2]) - 0.5)
        assert fake[0].diameter_px == pytest.approx(0.8 * ov.size_px)
        # Kinds the set does not know give nothing.
        assert len(camera(sv, params()).measure(0.0).detections) == 1
    finally:
        sv.close()
    sc = make_scenario(target={"pattern": {"type": "hover", "center_m": [0.0, 0.0, 8.0]}},
                       objects=[{**box, "position_m": [1.0, 0.0, 6.4]}])
    sv = SyntheticViews(sc, camera="grabber_body")
    try:
        hover_target(sv)
        ball = sv.world.ball_position()
        look_from(sv, ball + np.array([-10.0, 0.0, 0.0]), ball, 320.0, 240.0)
        none = ObjectFalsePositives([1.0, 1000.0], [0.0], [50])
        in_front = camera(sv, params(objects={"decoy_box": none}, background_miss_prob=1.0)).measure(0.0)
        assert in_front.detections == ()
        assert len(camera(sv, params(objects={"decoy_box": none})).measure(0.0).detections) == 1
    finally:
        sv.close()


def test_a_decoy_ball_is_dropped_when_the_drone_stage_applies_and_kept_when_the_drone_is_too_small(decoy_scene):
    sv = decoy_scene
    hover_target(sv)
    ball = sv.world.ball_position()
    between = ball + np.array([0.0, 1.25, 0.0])
    p = params(drone_stage_min_width_px=30.0)
    got = {}
    for dist in (6.0, 25.0):
        look_from(sv, between + np.array([-dist, 0.0, 0.0]), between, 320.0, 300.0)
        R, pc = sv.rig.pose("grabber_body")
        drone = sv.truth.drone_view("grabber_body", (R, pc))
        assert drone is not None and drone.in_image > 0.999
        width = drone.box[2] - drone.box[0]
        obs = camera(sv, p).measure(0.0)
        without = camera(sv, params(drone_stage_min_width_px=None)).measure(0.0)
        u_ball = sv.truth.ball_view("grabber_body").u
        got[dist] = (width, [d.u for d in obs.detections], len(without.detections), u_ball, obs, drone.box)
        # The frame says the drone detector ran (so no box is no drone); without a drone stage, not.
        assert obs.drone_checked and not without.drone_checked and without.drone_boxes == ()
    (w_near, near, n_near, u_near, o_near, box), (w_far, far, n_far, _, o_far, _) = got[6.0], got[25.0]
    assert w_near >= 30.0 > w_far
    # Near: the drone detector finds the drone, and only the ball under it is kept.
    assert n_near == 2 and near == [pytest.approx(u_near)]
    assert len(o_near.drone_boxes) == 1 and o_near.drone_boxes[0][:4] == pytest.approx(tuple(box))
    # Far: the drone is too small to be found; both balls pass, as in the real cascade.
    assert n_far == 2 and len(far) == 2 and o_far.drone_boxes == ()


def test_ray_box_and_sphere_visibility_geometry():
    box = OrientedBox("b", np.array([5.0, 0.0, 0.0]), np.eye(3), np.array([0.5, 0.5, 0.5]))
    dirs = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    dist = ray_box_distance(np.zeros(3), dirs, box)
    assert dist[0] == pytest.approx(4.5) and math.isinf(dist[1]) and math.isinf(dist[2])
    K = intrinsics_from_fovy(640, 480, 43.3)
    R = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # looking along world x
    v = sphere_view(K, R, np.zeros(3), np.array([10.0, 0.0, 0.0]), 0.18, (box,))
    assert v.visible == 0.0 and v.in_image == 1.0 and v.centre_occluded_by == "b"
    v = sphere_view(K, R, np.zeros(3), np.array([3.0, 0.0, 0.0]), 0.18, (box,))
    assert v.visible == 1.0 and v.centre_occluded_by is None
    assert sphere_view(K, R, np.zeros(3), np.array([-3.0, 0.0, 0.0]), 0.18) is None


def test_boxes_skipped_by_their_bounding_sphere_leave_every_view_as_traced(monkeypatch):
    """Occluders the view leaves out untraced (beyond the sphere, or outside its cone of rays)
    could not have hidden any of it: over random scenes, boxes grazing the sphere's cone and
    lying just behind or in front of it included, every view equals the one traced through all."""
    import aircatch.geometry.occlusion as occlusion
    rng = np.random.default_rng(7)
    K = intrinsics_from_fovy(640, 480, 43.3)
    R = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    scenes = []
    for _ in range(300):
        # Some in the image, some in front of the camera but out of its view.
        centre = np.array([rng.uniform(2.0, 30.0), *rng.uniform(-12.0, 12.0, 2)])
        boxes = []
        for i in range(4):
            q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
            # Near the line of sight, at ranges from the camera to beyond the ball.
            p = centre * rng.uniform(0.2, 1.3) + rng.normal(scale=0.6, size=3)
            boxes.append(OrientedBox(f"b{i}", p, q, rng.uniform(0.05, 0.6, 3)))
        scenes.append((centre, tuple(boxes)))
    verdicts = []
    real = occlusion._cannot_block
    monkeypatch.setattr(occlusion, "_cannot_block", lambda *a: verdicts.append(real(*a)) or verdicts[-1])
    culled = [sphere_view(K, R, np.zeros(3), c, 0.5, b) for c, b in scenes]
    monkeypatch.setattr(occlusion, "_cannot_block", lambda *a: False)
    traced = [sphere_view(K, R, np.zeros(3), c, 0.5, b) for c, b in scenes]
    assert culled == traced
    for (c, boxes), v in zip(scenes, culled):
        if v is not None:  # the centre's occluder: the first box its ray enters short of the sphere
            to_c = c / np.linalg.norm(c)
            first = next((b.name for b in boxes if ray_box_distance(np.zeros(3), to_c[None], b)[0]
                          < v.distance_m - 0.25), None)
            assert v.centre_occluded_by == first
    hidden = sum(v is not None and v.visible < v.in_image for v in traced)
    centre_hidden_out_of_view = sum(v is not None and v.in_image == 0.0 and v.centre_occluded_by is not None
                                    for v in traced)
    assert sum(verdicts) > 100 and len(verdicts) - sum(verdicts) > 100
    assert hidden > 30 and centre_hidden_out_of_view > 5

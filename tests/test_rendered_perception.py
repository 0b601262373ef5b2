"""Detection, tracking, range and the cascade on frames rendered by the simulator, against the
exact geometry of the world; the rendered and the model camera in a running simulation; and the
fast camera model's statistics against the real pipeline's on a held-back rendered set."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from aircatch.config import load_scenario
from aircatch.experiments.dataset import POST_VIEWS
from aircatch.experiments.camera_model_agreement import Tolerances, compare_bins, false_positive_figures
from aircatch.experiments.fit_camera_model import FitOptions, fit_world, render_kind
from aircatch.experiments.simulation import Simulation
from aircatch.experiments.synthetic import SyntheticViews, ViewSettings
from aircatch.geometry.rotations import R_BC_FORWARD, euler_to_matrix
from aircatch.messages import CameraFrame, TrackState
from aircatch.perception.ball_detector import BallDetector
from aircatch.perception.cascade import BallCascade, CascadeParams
from aircatch.perception.drone_detector import DroneDetection
from aircatch.perception.range import estimate_from_detection, estimate_from_track
from aircatch.perception.tracker import BallTracker
from aircatch.sensors.camera_kind import CameraKind
from aircatch.sensors.camera_model import ModelBallCamera, load_camera_model_params
from aircatch.sensors.image_degradation import Degradation
from aircatch.sensors.rendered_camera import RenderedBallCamera
from aircatch.world.cameras import CameraRig
from conftest import scenario as make_scenario
from render_helpers import hover_target, is_match, look_from, plain_scene

D_BALL = 0.18


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    n = cv2.getNumThreads()
    cv2.setNumThreads(1)
    yield
    cv2.setNumThreads(n)


@pytest.fixture(scope="module")
def plain(request):
    sv = SyntheticViews(plain_scene(make_scenario))
    request.addfinalizer(sv.close)
    return sv


@pytest.fixture(scope="module")
def decoys(request):
    sv = SyntheticViews(load_scenario("decoys"))
    request.addfinalizer(sv.close)
    return sv


class TruthDrones:
    """A drone detector that reports the target drone's true box (the trained one is not yet
    good enough on renders to test the cascade's logic with)."""

    def __init__(self, sv: SyntheticViews):
        self.sv = sv
        self.calls = 0

    def detect(self, image, t=None):
        self.calls += 1
        v = self.sv.truth.drone_view(self.sv.camera)
        # Only drones wholly in the image (the cascade ignores boxes cut by the border).
        return [] if v is None or v.in_image < 0.999 else [DroneDetection(t, *v.box, 0.9)]


def test_detection_recall_centre_and_range_on_random_views(plain):
    rng = np.random.default_rng(11)
    det = BallDetector()
    n_ok = n_hit = 0
    centre, rng_err = [], []
    for _ in range(150):
        v = plain.sample(rng, ViewSettings(distance_m=(1.5, 40.0), aim_drone_share=0.0))
        b = v.ball
        if b is None or b.d < 6.0 or b.visible < 0.5:
            continue
        n_ok += 1
        m = [d for d in det.detect(v.image) if is_match(d, b)]
        if not m:
            continue
        n_hit += 1
        centre.append(math.hypot(m[0].u - b.u, m[0].v - b.v))
        if b.distance_m <= 15.0:
            r = estimate_from_detection(v.intrinsics, m[0], D_BALL).range_m
            rng_err.append(abs(r - b.distance_m) / b.distance_m)
    assert n_ok >= 80 and len(rng_err) >= 40
    assert n_hit / n_ok >= 0.98
    assert np.median(centre) <= 1.0
    assert np.median(rng_err) <= 0.05


def test_tracking_and_range_on_an_approach(plain):
    det, trk = BallDetector(), BallTracker()
    ball0 = None
    centre, rng_err, ids, unconfirmed_near = [], [], set(), 0
    n = 120
    for k in range(n):
        t = k / 30.0
        # The ball swings on its rod (pendulum period about 2.5 s) while the camera closes in from
        # 25 m to 3 m in 4 s at a constant relative rate (1.6 m/s at the end), the ball wandering
        # across the image.
        a = math.radians(8.0) * math.sin(2 * math.pi * t / 2.5)
        hover_target(plain, a, 0.5 * a)
        if ball0 is None:
            ball0 = plain.world.ball_position()
        dist = 25.0 * (3.0 / 25.0) ** (k / (n - 1))
        eye = ball0 + np.array([-dist, 0.3 * dist, 0.1 * dist])
        look_from(plain, eye, ball0, 320 + 120 * math.sin(t), 240 + 60 * math.cos(1.3 * t))
        v = plain.render()
        track = trk.step(t, det.detect(v.image, t))
        if track is None or track.state is not TrackState.CONFIRMED:
            unconfirmed_near += dist <= 16.0
            continue
        ids.add(track.track_id)
        b = v.ball
        centre.append(math.hypot(track.u - b.u, track.v - b.v))
        if b.distance_m <= 15.0:
            est = estimate_from_track(v.intrinsics, track, D_BALL)
            rng_err.append(abs(est.range_m - b.distance_m) / b.distance_m)
    # One track, confirmed from 16 m (a 7 px ball) at the latest, kept to the end.
    assert len(ids) == 1 and unconfirmed_near == 0
    assert np.median(centre) <= 1.0
    assert len(rng_err) >= 30 and np.median(rng_err) <= 0.05


def test_ball_leaving_and_reentering_the_view_keeps_its_track(plain):
    det, trk = BallDetector(), BallTracker()
    hover_target(plain)
    ball = plain.world.ball_position()
    eye = ball + np.array([-8.0, 1.0, 0.5])
    out_frames, back_at, tracks = 0, None, []
    was_out = False
    for k in range(75):
        t = k / 30.0
        # The UAV turns away and back: the ball runs out of the right edge and returns.
        look_from(plain, eye, ball, 320 + 420 * math.sin(math.pi * t / 2.0), 240.0)
        v = plain.render()
        tracks.append(trk.step(t, det.detect(v.image, t)))
        if v.ball.in_image == 0.0:
            out_frames += 1
            was_out = True
        elif was_out and back_at is None and v.ball.in_image == 1.0:
            back_at = k
    assert out_frames >= 10 and back_at is not None
    assert {tr.track_id for tr in tracks if tr is not None} == {1}
    again = [k for k in range(back_at, len(tracks)) if tracks[k].state is TrackState.CONFIRMED
             and tracks[k].time_since_seen == 0.0]
    assert again and again[0] - back_at <= 3
    assert all(tracks[k].state is TrackState.CONFIRMED for k in range(again[0], len(tracks)))


def _observer_views(sv: SyntheticViews, n: int, seed: int):
    """The decoys scene from around the observer's post: the target ahead, the red box, the
    decoy ball on its pole and the red roof in view from various heights and headings."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield sv.sample(rng, POST_VIEWS)


@pytest.mark.slow
def test_decoys_scene_false_detections_and_two_balls(decoys):
    det = BallDetector()
    truth = TruthDrones(decoys)
    cascade = BallCascade(det, truth, CascadeParams(verify_single=True))
    n = 150
    false_det = false_cascade = two_balls = n_drone = 0
    for v in _observer_views(decoys, n, seed=4):
        dets = det.detect(v.image)
        decoy = [d for _, d in v.decoys]
        # A red box, a roof or the background taken for a ball:
        if any(not (v.ball is not None and is_match(d, v.ball)) and not any(is_match(d, s) for s in decoy)
               for d in dets):
            false_det += 1
        res = cascade.process(v.image, v.intrinsics, 0.0, v.R_WC.T @ np.array([0.0, 0.0, -1.0]))
        if not res.drone_boxes:
            continue
        n_drone += 1
        # With the drone detected, anything but the real ball is a false detection.
        if any(not (v.ball is not None and is_match(d, v.ball)) for d in res.detections):
            false_cascade += 1
        real = [d for d in dets if v.ball is not None and is_match(d, v.ball)]
        if real and any(is_match(d, s) for d in dets for s in decoy):
            two_balls += 1
            assert len(res.detections) == 1 and is_match(res.detections[0], v.ball)
    assert false_det <= 0.01 * n
    assert n_drone >= 100 and false_cascade <= 0.01 * n_drone
    assert two_balls >= 30


def test_cascade_fast_path_and_disambiguation_on_a_render(decoys):
    truth = TruthDrones(decoys)
    cascade = BallCascade(drone_detector=truth)
    # The observer's own view: the ball under the drone and the decoy ball on its pole.
    decoys.pose_target(np.array([10.0, 0.0, 6.0]), np.eye(3))
    decoys.pose_camera(euler_to_matrix(0.0, -0.05, -0.15) @ R_BC_FORWARD, np.array([0.0, 0.0, 4.5]))
    v = decoys.render()
    assert len(BallDetector().detect(v.image)) == 2
    res = cascade.process(v.image, v.intrinsics)
    assert truth.calls == 1 and len(res.detections) == 1 and is_match(res.detections[0], v.ball)
    assert len(res.rejected) == 1 and is_match(res.rejected[0], v.decoys[0][1])
    # The real ball alone in view: the drone detector is not run.
    decoys.pose_camera(euler_to_matrix(0.0, -0.1, 0.3) @ R_BC_FORWARD, np.array([0.0, 0.0, 4.5]))
    v = decoys.render()
    res = cascade.process(v.image, v.intrinsics)
    assert truth.calls == 1 and len(res.detections) == 1 and is_match(res.detections[0], v.ball)


class BrokenRig:
    """A camera rig whose renders fail (or give empty frames) on request."""

    def __init__(self, rig: CameraRig, mode: str):
        self.rig, self.mode = rig, mode

    def intrinsics(self, name):
        return self.rig.intrinsics(name)

    def pose(self, name):
        return self.rig.pose(name)

    def render(self, name):
        if self.mode == "raise":
            raise RuntimeError("GL context lost")
        f = self.rig.render(name)
        return CameraFrame(f.t, f.camera, np.zeros((0, 640, 3), np.uint8), f.intrinsics, f.R_WC, f.p_W)


def test_rendered_and_model_cameras_in_a_running_simulation():
    sc = make_scenario(target={"pattern": {"type": "hover", "center_m": [12.0, 0.0, 4.0]}})
    sim = Simulation(sc)
    rig = CameraRig(sim.world)
    pose = sim.vehicles["grabber"].camera_poses()["grabber_body"]
    rendered = RenderedBallCamera(rig, "grabber_body", 30.0, pose, BallCascade())
    model = ModelBallCamera(sim.world, rig, "grabber_body", 30.0, load_camera_model_params(kind="body"),
                            np.random.default_rng(0), pose)
    broken = RenderedBallCamera(BrokenRig(rig, "raise"), "grabber_body", 30.0, pose)
    empty = RenderedBallCamera(BrokenRig(rig, "empty"), "grabber_body", 30.0, pose)
    # A camera whose sensor adds 4 grey levels of noise to every frame (no blur, exposure right).
    noisy = RenderedBallCamera(rig, "grabber_body", 30.0, pose, BallCascade(),
                               degradation=Degradation(None, None, 4.0), rng=np.random.default_rng(2))
    got_r, got_m, got_n = [], [], []
    for _ in range(51):  # 0.5 s at the 100 Hz control rate, frames at the first tick of each
        for cam, out in ((rendered, got_r), (model, got_m), (broken, None), (empty, None), (noisy, got_n)):
            obs = cam.observe(sim.t)
            if obs is not None and out is not None:
                out.append(obs)
        sim.step()
    rig.close()
    assert [o.t for o in got_r] == [o.t for o in got_m]
    assert got_r[0].t == 0.0 and len(got_r) == 16
    assert all(got_r[0].image is not None and o.image.shape == (480, 640, 3) for o in got_r)
    # The rendered pipeline and the model see the same ball, within a pixel.
    pairs = [(r.detections[0], m.detections[0]) for r, m in zip(got_r, got_m) if r.detections and m.detections]
    assert len(pairs) >= 14
    assert all(math.hypot(a.u - b.u, a.v - b.v) < 1.0 and abs(a.diameter_px - b.diameter_px) < 1.0
               for a, b in pairs)
    # The degraded camera sees the same scene through its noise, and still finds the ball.
    diff = np.concatenate([n.image.astype(float) - r.image for n, r in zip(got_n, got_r)])
    assert np.std(diff) == pytest.approx(4.0, rel=0.1)
    assert sum(1 for n in got_n if n.detections) >= 14
    with pytest.raises(ValueError, match="needs an rng"):
        RenderedBallCamera(rig, "grabber_body", 30.0, pose, degradation=Degradation(None, None, 4.0))
    # Failed renders and empty frames cost their frames only, and are counted.
    assert broken.n_frames == 16 and broken.failures == {"render:RuntimeError": 16}
    assert empty.n_failures == 16 and "pipeline:FrameError" in empty.failures
    assert "empty" in empty.last_error


@pytest.mark.slow
@pytest.mark.parametrize("kind", list(CameraKind))
def test_camera_model_agrees_with_the_pipeline_on_a_held_back_set(kind):
    """Each packaged set was fitted on views of the fit world with its seed; this set is rendered
    the same way with another seed (``aircatch eval camera-model`` does it on more frames)."""
    params = load_camera_model_params(kind=kind)
    opts = FitOptions(frames=150, sequences=1, sequence_frames=2, seed=1234)
    assert params.fit["seed"] != opts.seed
    records, _ = render_kind(fit_world(params.fit["scenario"], params.fit["decoys_from"]), kind, opts)
    # Coarse: the bins with 10 balls or more.
    bins = compare_bins(records, params, np.random.default_rng(5), tol=Tolerances(min_balls=10, min_hits=8))
    assert len(bins) >= 3
    assert not [b for b in bins if b.problems], [(b.table, b.lo, b.problems) for b in bins if b.problems]
    # Over all those bins the misses are as many as the model expects (chi-square, p > 0.001).
    from scipy.stats import chi2

    assert chi2.sf(sum(b.z ** 2 for b in bins), len(bins)) > 1e-3
    k, e = false_positive_figures(records, params)
    assert abs(k - e) <= max(3 * math.sqrt(max(e, 1.0)), 0.02 * len(records)), (k, e)

"""The fast camera model: ball detections straight from ground truth, with the errors of the real
image pipeline.

Per frame, for the ball and for each decoy ball of the scene (which the colour-and-shape
detector cannot tell from the real one):

1. geometry: the image circle a detector fits to the sphere (:func:`sphere_image_circle`), the
   fraction of it inside the image and not hidden (the target drone's body and propellers as a
   box, the other UAVs, the static objects; never the camera's own UAV); a ball less than
   ``min_visible`` visible is not seen;
2. detection: missed when its :class:`~aircatch.sensors.miss_process.MissProcess` is in its bad
   state, a two-state chain whose stationary miss probability is p_miss(d), d the apparent
   diameter in px, and whose bad spells last ``burst_frames`` frames on average: misses come in
   runs, as on consecutive rendered frames.  A ball whose circle overlaps the image box of a red
   static object is missed more often still, by ``background_miss_prob``: the colour detector
   merges the two into one blob that is no circle;
3. errors: centre + N(0, sigma_c(d)^2) per axis, diameter + bias_d(d) + N(0, sigma_d(d)^2);
   balls cut by the image border use their own table.

Then false positives: on each red static object in view (a box, a roof) a detection with a
probability by the object's apparent size, in runs of its own; elsewhere a Poisson number per
frame (clutter), placed by a coarse spatial histogram, with log-normal diameters.

Last, the cascade's drone stage (:mod:`aircatch.perception.cascade`, run on every frame as in
missions, a lone ball included): when the target drone's box lies wholly in the image at least
``drone_stage_min_width_px`` wide, the drone detector finds it, its box (the true one) is
reported, and only the ball hanging from it is kept (decoys and false positives are dropped).
Otherwise the frame reports that the detector found no drone, which is what lets perception
refute a red ball with no drone above it (:mod:`aircatch.perception.hanging`).

The functions of d are tables over bins of apparent diameter, interpolated linearly in log d
between bin centres and held constant beyond the outer ones.  There is one parameter set per
:class:`~aircatch.sensors.camera_kind.CameraKind` (the distances and sizes a camera sees differ
by kind), fitted to the real pipeline on rendered frames by ``aircatch fit camera-model``
(:mod:`aircatch.experiments.fit_camera_model`) and stored in ``camera_model_params.json`` next
to this module.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from aircatch.config.models import ObjectKind
from aircatch.data_files import read_json
from aircatch.errors import AircatchError
from aircatch.geometry.occlusion import SphereView
from aircatch.messages import BallDetection, CameraObservation
from aircatch.sensors.camera_kind import CameraKind, camera_kind
from aircatch.sensors.camera_pose import CameraPose
from aircatch.sensors.miss_process import MissProcess
from aircatch.sensors.scene_truth import ObjectView, SceneTruth
from aircatch.world.cameras import CameraRig
from aircatch.world.world import World

DEFAULT_PARAMS_PATH = Path(__file__).resolve().parent / "camera_model_params.json"
_TABLE_KEYS = ("miss_prob", "centre_sigma_px", "diameter_bias_px", "diameter_sigma_px", "score")
# A drone box with at least this fraction of its area inside the image counts as whole, as a
# sphere does (SphereView.border_cut): the cascade does not use boxes cut by the border.
_WHOLE_IN_IMAGE = 0.999
# Score of the drone box the model reports: the detector's confidence on a whole, large box.
_DRONE_SCORE = 0.9


class CameraModelError(AircatchError):
    """The camera model's parameter file is missing, unreadable or inconsistent."""


@dataclass(frozen=True)
class ErrorTable:
    """Detection statistics per bin of apparent diameter (all lists one per bin)."""

    miss_prob: list[float]
    centre_sigma_px: list[float]  # 1-sigma per image axis
    diameter_bias_px: list[float]  # median of (detected - true)
    diameter_sigma_px: list[float]  # robust 1-sigma about the bias
    score: list[float]  # median detector score
    n: list[int]  # balls in the bin in the fit (0: filled from neighbours)


@dataclass(frozen=True)
class FalsePositiveModel:
    """False detections per frame away from any object (clutter): a Poisson rate, a spatial
    histogram over a ``grid`` (columns, rows) of the image (row-major cell probabilities) and
    log-normal diameters."""

    rate_per_frame: float = 0.0
    grid: tuple[int, int] = (4, 3)
    cell_prob: list[float] = field(default_factory=lambda: [1.0 / 12] * 12)
    log_diameter_mean: float = math.log(8.0)
    log_diameter_sigma: float = 0.6
    score: float = 0.8
    n: int = 0


@dataclass(frozen=True)
class ObjectFalsePositives:
    """Detections on one kind of static object (a red box, a roof).

    ``prob`` is the probability, per bin of the object's apparent size (``size_bins_px``, the
    square root of its image box's area), that a frame holds a detection on it; ``n`` the
    object views per bin in the fit.  Frames with a detection come in runs of ``run_frames``
    on average (a :class:`MissProcess` whose bad state is "detected").  The detection sits at
    the box's centre plus N(0, (offset_sigma size)^2) per axis, ``diameter_ratio`` times the
    size across.
    """

    size_bins_px: list[float]
    prob: list[float]
    n: list[int]
    run_frames: float | None = None
    diameter_ratio: float = 0.5
    offset_sigma: float = 0.2
    score: float = 0.8

    def prob_at(self, size_px: float) -> float:
        e = np.log(np.asarray(self.size_bins_px, float))
        return float(np.interp(math.log(max(size_px, 1e-3)), 0.5 * (e[:-1] + e[1:]), self.prob))


@dataclass(frozen=True)
class CameraModelParams:
    """Everything the fast camera model draws from for one kind of camera; see the module's
    description."""

    bins_px: list[float]
    full: ErrorTable
    cut: ErrorTable
    false_positives: FalsePositiveModel = FalsePositiveModel()
    # Detections on static objects, by ObjectKind value; a kind not here gives none.
    objects: dict[str, ObjectFalsePositives] = field(default_factory=dict)
    # Mean number of consecutive frames a ball is missed (see miss_process); None: misses are
    # independent from frame to frame.
    burst_frames: float | None = None
    # Probability of a miss, on top of the table's, of a ball whose circle overlaps the image
    # box of a static object of a kind in ``objects``, and how many such balls the fit had.
    background_miss_prob: float = 0.0
    background_n: int = 0
    min_visible: float = 0.5
    # Floor of the covariance the model reports (px), as the detector's sigma_floor_px.
    sigma_floor_px: float = 0.25
    # Emulate the cascade's drone stage: with more than one detection, only the ball is kept
    # while the target drone's box is whole in the image and at least this wide (px).  None:
    # no drone stage.
    drone_stage_min_width_px: float | None = None
    # The CameraKind value the set was fitted for (None: any).
    kind: str | None = None
    fit: dict = field(default_factory=dict)

    # ------------------------------------------------------------------------------ tables
    def _centres(self) -> np.ndarray:
        e = np.log(np.asarray(self.bins_px, float))
        return 0.5 * (e[:-1] + e[1:])

    def miss_prob(self, view: SphereView, touching: bool) -> float:
        """Stationary miss probability of a sphere seen as ``view``, touching a red object's
        image or not (:func:`on_object`)."""
        p = self.lookup(view.d, view.border_cut)["miss_prob"]
        return 1.0 - (1.0 - p) * (1.0 - self.background_miss_prob) if touching else p

    def lookup(self, d_px: float, border_cut: bool) -> dict[str, float]:
        """The table's values at apparent diameter ``d_px``."""
        table = self.cut if border_cut else self.full
        x = math.log(max(d_px, 1e-3))
        c = self._centres()
        return {k: float(np.interp(x, c, getattr(table, k))) for k in _TABLE_KEYS}

    # ---------------------------------------------------------------------------------- I/O
    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict, source: str = "<dict>") -> "CameraModelParams":
        try:
            bins = [float(b) for b in d["bins_px"]]
            tables = {}
            for name in ("full", "cut"):
                t = d[name]
                tables[name] = ErrorTable(**{k: [float(x) for x in t[k]] for k in _TABLE_KEYS},
                                          n=[int(x) for x in t["n"]])
            f = dict(d.get("false_positives", {}))
            if "cell_prob" in f:  # stored rounded: renormalise
                total = sum(float(x) for x in f["cell_prob"])
                f["cell_prob"] = [float(x) / total for x in f["cell_prob"]] if total > 0 else f["cell_prob"]
            fp = FalsePositiveModel(**{**f, "grid": tuple(f.get("grid", (4, 3)))})
            objects = {}
            for k, o in dict(d.get("objects", {})).items():
                objects[str(k)] = ObjectFalsePositives(
                    size_bins_px=[float(x) for x in o["size_bins_px"]], prob=[float(x) for x in o["prob"]],
                    n=[int(x) for x in o["n"]],
                    run_frames=None if o.get("run_frames") is None else float(o["run_frames"]),
                    diameter_ratio=float(o.get("diameter_ratio", 0.5)),
                    offset_sigma=float(o.get("offset_sigma", 0.2)), score=float(o.get("score", 0.8)))
            w = d.get("drone_stage_min_width_px")
            burst = d.get("burst_frames")
            p = cls(bins_px=bins, full=tables["full"], cut=tables["cut"], false_positives=fp,
                    objects=objects, burst_frames=None if burst is None else float(burst),
                    background_miss_prob=float(d.get("background_miss_prob", 0.0)),
                    background_n=int(d.get("background_n", 0)),
                    min_visible=float(d.get("min_visible", 0.5)),
                    sigma_floor_px=float(d.get("sigma_floor_px", 0.25)),
                    drone_stage_min_width_px=None if w is None else float(w),
                    kind=d.get("kind"), fit=dict(d.get("fit", {})))
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise CameraModelError(f"{source}: not a camera model parameter set ({type(e).__name__}: {e})") from e
        p.check(source)
        return p

    def check(self, source: str = "<params>") -> None:
        """Raise CameraModelError unless the tables are consistent and in range; the message
        names the field."""
        nb = len(self.bins_px) - 1
        if nb < 1 or any(b <= a for a, b in zip(self.bins_px, self.bins_px[1:])) or self.bins_px[0] <= 0:
            raise CameraModelError(f"{source}: bins_px must be positive and increasing, got {self.bins_px}")
        for name in ("full", "cut"):
            t = getattr(self, name)
            for k in (*_TABLE_KEYS, "n"):
                v = getattr(t, k)
                if len(v) != nb:
                    raise CameraModelError(f"{source}: {name}.{k} has {len(v)} values for {nb} bins")
                if not all(math.isfinite(x) for x in v):
                    raise CameraModelError(f"{source}: {name}.{k} holds a non-finite value")
            if any(not 0.0 <= x <= 1.0 for x in t.miss_prob):
                raise CameraModelError(f"{source}: {name}.miss_prob must lie in [0, 1]")
            if any(x < 0 for x in (*t.centre_sigma_px, *t.diameter_sigma_px)):
                raise CameraModelError(f"{source}: {name} sigmas must be >= 0")
            if any(x < 0 for x in t.n):
                raise CameraModelError(f"{source}: {name}.n must be >= 0")
        fp = self.false_positives
        if fp.rate_per_frame < 0 or len(fp.cell_prob) != fp.grid[0] * fp.grid[1] or \
                abs(sum(fp.cell_prob) - 1.0) > 1e-4 or fp.log_diameter_sigma < 0:
            raise CameraModelError(f"{source}: false_positives is inconsistent: {fp}")
        kinds = {k.value for k in ObjectKind} - {ObjectKind.DECOY_BALL.value}
        for k, o in self.objects.items():
            where = f"{source}: objects.{k}"
            if k not in kinds:
                raise CameraModelError(f"{where}: not an object kind that can be taken for a ball "
                                       f"(one of {', '.join(sorted(kinds))})")
            sb = o.size_bins_px
            if len(sb) < 2 or sb[0] <= 0 or any(b <= a for a, b in zip(sb, sb[1:])):
                raise CameraModelError(f"{where}.size_bins_px must be positive and increasing, got {sb}")
            if len(o.prob) != len(sb) - 1 or len(o.n) != len(sb) - 1:
                raise CameraModelError(f"{where}: prob and n need {len(sb) - 1} values (one per size bin)")
            if any(not 0.0 <= x <= 1.0 for x in o.prob):
                raise CameraModelError(f"{where}.prob must lie in [0, 1]")
            if o.run_frames is not None and not o.run_frames >= 1.0:
                raise CameraModelError(f"{where}.run_frames must be >= 1 frame (or null), got {o.run_frames}")
            if not (o.diameter_ratio > 0 and o.offset_sigma >= 0):
                raise CameraModelError(f"{where}: diameter_ratio must be > 0 and offset_sigma >= 0")
        if self.burst_frames is not None and not (math.isfinite(self.burst_frames) and self.burst_frames >= 1.0):
            raise CameraModelError(f"{source}: burst_frames must be a number of frames >= 1 (or null), "
                                   f"got {self.burst_frames}")
        if not 0.0 <= self.background_miss_prob <= 1.0 or self.background_n < 0:
            raise CameraModelError(f"{source}: background_miss_prob must lie in [0, 1] and background_n be >= 0")
        w = self.drone_stage_min_width_px
        if w is not None and not (math.isfinite(w) and w > 0):
            raise CameraModelError(f"{source}: drone_stage_min_width_px must be > 0 px (or null), got {w}")
        if not 0.0 < self.min_visible <= 1.0:
            raise CameraModelError(f"{source}: min_visible must lie in (0, 1]")
        if self.kind is not None and self.kind not in {k.value for k in CameraKind}:
            raise CameraModelError(f"{source}: kind {self.kind!r} is not one of "
                                   f"{', '.join(k.value for k in CameraKind)}")


def _short(x):
    """Floats to 6 significant digits, through dicts and lists."""
    if isinstance(x, float):
        return float(f"{x:.6g}")
    if isinstance(x, dict):
        return {k: _short(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_short(v) for v in x]
    return x


def save_camera_model_params(path: str | Path, sets: dict[str, CameraModelParams]) -> None:
    """Write parameter sets by kind (``{"kinds": {kind: set}}``) as JSON."""
    data = {"kinds": {k: _short(p.to_dict()) for k, p in sets.items()}}
    Path(path).write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")


def read_camera_model_file(path: str | Path | None = None) -> dict[str, CameraModelParams]:
    """Every parameter set of a file by kind (the packaged fit by default).  A file of a single
    set (the format before kinds) gives it under its own kind, or under "" if it names none."""
    path = Path(path) if path is not None else DEFAULT_PARAMS_PATH
    data = read_json(path, "camera model parameters", CameraModelError)
    if not isinstance(data, dict):
        raise CameraModelError(f"{path}: not a camera model parameter file (a JSON object)")
    if "kinds" not in data:
        p = CameraModelParams.from_dict(data, str(path))
        return {p.kind or "": p}
    if not isinstance(data["kinds"], dict) or not data["kinds"]:
        raise CameraModelError(f"{path}: kinds must map camera kinds to parameter sets")
    out = {}
    for k, d in data["kinds"].items():
        p = CameraModelParams.from_dict(d, f"{path} kinds.{k}")
        if p.kind != k:
            raise CameraModelError(f"{path} kinds.{k}: the set says kind {p.kind!r}")
        out[k] = p
    return out


def load_camera_model_params(path: str | Path | None = None,
                             kind: CameraKind | str | None = None) -> CameraModelParams:
    """The parameter set of ``kind`` from a file (the packaged fit by default).

    A file of several sets needs ``kind``; a file of a single set gives it, and when both it and
    ``kind`` name a kind they must agree.
    """
    sets = read_camera_model_file(path)
    src = str(path if path is not None else DEFAULT_PARAMS_PATH)
    k = None if kind is None else CameraKind(kind).value
    if len(sets) == 1 and "" in sets:
        return sets[""]
    if k is None:
        if len(sets) == 1:
            return next(iter(sets.values()))
        raise CameraModelError(f"{src} holds the sets {', '.join(sets)}: name the camera kind")
    if k not in sets:
        raise CameraModelError(f"{src} has no parameter set for camera kind {k!r}; it has {', '.join(sets)}")
    return sets[k]


# ------------------------------------------------------------------------------------ drawing
def on_object(view: SphereView, objects: list[ObjectView]) -> bool:
    """Does the sphere's circle (its bounding square) overlap any of the objects' image boxes?"""
    r = 0.5 * view.d
    # Circles are in pixel-centre coordinates, boxes in pixel edges.
    x, y = view.u + 0.5, view.v + 0.5
    return any(o.box[0] <= x + r and x - r <= o.box[2] and o.box[1] <= y + r and y - r <= o.box[3]
               for o in objects)


def draw_detection(view: SphereView, params: CameraModelParams, rng: np.random.Generator,
                   t: float, miss: MissProcess | None = None, touching: bool = False) -> BallDetection | None:
    """One draw of the pipeline's detection of a sphere seen as ``view``; None when missed or
    less than ``min_visible`` of it is visible.  With ``miss`` (the sphere's process in this
    camera) misses follow the chain with ``params.burst_frames``; without, each frame is drawn
    alone.  ``touching``: its circle overlaps a red object's image (see :func:`on_object`)."""
    if view.visible < params.min_visible:
        if miss is not None:
            miss.reset()
        return None
    cut = view.border_cut
    s = params.lookup(view.d, cut)
    p = params.miss_prob(view, touching)
    if miss is not None:
        if miss.step(p, params.burst_frames, rng):
            return None
    elif rng.uniform() < p:
        return None
    sc, sd = s["centre_sigma_px"], s["diameter_sigma_px"]
    du, dv, dd = rng.normal(size=3)
    floor = params.sigma_floor_px
    rc = math.hypot(floor, sc)
    return BallDetection(
        t=t, u=view.u + sc * du, v=view.v + sc * dv,
        diameter_px=max(view.d + s["diameter_bias_px"] + sd * dd, 1.0),
        score=min(max(s["score"], 0.0), 1.0), border_cut=cut, cov_uv=np.eye(2) * rc * rc,
        diameter_sigma_px=math.hypot(floor, sd))


def draw_object_detection(view: ObjectView, model: ObjectFalsePositives, params: CameraModelParams,
                          rng: np.random.Generator, t: float, process: MissProcess | None = None
                          ) -> BallDetection | None:
    """A false detection on a static object in view, or None."""
    size = view.size_px
    p = model.prob_at(size)
    hit = process.step(p, model.run_frames, rng) if process is not None else bool(rng.uniform() < p)
    if not hit:
        return None
    x0, y0, x1, y1 = view.box
    du, dv = rng.normal(size=2) * model.offset_sigma * size
    s = math.hypot(params.sigma_floor_px, 0.5)
    return BallDetection(t=t, u=0.5 * (x0 + x1) - 0.5 + du, v=0.5 * (y0 + y1) - 0.5 + dv,
                         diameter_px=max(model.diameter_ratio * size, 2.0), score=model.score,
                         border_cut=False, cov_uv=np.eye(2) * s * s, diameter_sigma_px=2 * s)


def draw_false_positives(params: CameraModelParams, width: int, height: int,
                         rng: np.random.Generator, t: float) -> list[BallDetection]:
    """False detections of one frame away from any object."""
    fp = params.false_positives
    if fp.rate_per_frame <= 0:
        return []
    n = int(rng.poisson(fp.rate_per_frame))
    out = []
    cols, rows = fp.grid
    for _ in range(n):
        cell = int(rng.choice(len(fp.cell_prob), p=fp.cell_prob))
        cy, cx = divmod(cell, cols)
        u = (cx + rng.uniform()) * width / cols - 0.5
        v = (cy + rng.uniform()) * height / rows - 0.5
        d = float(np.exp(rng.normal(fp.log_diameter_mean, fp.log_diameter_sigma)))
        s = math.hypot(params.sigma_floor_px, 0.5)
        out.append(BallDetection(t=t, u=u, v=v, diameter_px=min(max(d, 2.0), float(min(width, height))),
                                 score=fp.score, border_cut=False, cov_uv=np.eye(2) * s * s,
                                 diameter_sigma_px=2 * s))
    return out


class ModelBallCamera:
    """A :class:`~aircatch.sensors.ball_camera.BallCamera` that draws detections from ground truth.

    Parameters
    ----------
    world, rig : the simulated world and its cameras.
    name : the camera.
    rate_hz : frame rate; frames are due at t = 0, 1/rate, 2/rate, ...
    params : the fitted error model (the packaged set of the camera's kind if None).
    rng : the camera's random stream (every draw, misses included, comes from it).
    pose : the UAV's own estimate of this camera's pose at a time
        (:class:`~aircatch.sensors.camera_pose.EstimatedCameraPose`); the observation carries
        it.  Detections are drawn from the camera's true pose.
    kind : the camera's kind; from its config (:func:`camera_kind`) if None.

    Raises
    ------
    CameraModelError
        If ``params`` were fitted for another kind of camera.
    """

    def __init__(self, world: World, rig: CameraRig, name: str, rate_hz: float,
                 params: CameraModelParams | None, rng: np.random.Generator,
                 pose: Callable[[float], CameraPose], kind: CameraKind | None = None) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self.world = world
        self.rig = rig
        self.name = name
        self.rate_hz = float(rate_hz)
        self.kind = kind if kind is not None else camera_kind(world.scenario, name)
        self.params = params if params is not None else load_camera_model_params(kind=self.kind)
        if self.params.kind is not None and self.params.kind != self.kind.value:
            raise CameraModelError(f"camera {name} is a {self.kind.value} camera; the parameters given "
                                   f"were fitted for {self.params.kind}")
        self.rng = rng
        self.pose = pose
        self.K = rig.intrinsics(name)
        self.truth = SceneTruth(world, rig)
        # One chain per object in view: misses of the ball and of each decoy ball, and the runs
        # of false detections on each static object.
        self._chains: dict[str, MissProcess] = {}
        self._k_next = 0
        self.n_frames = 0

    def observe(self, t: float) -> CameraObservation | None:
        """The frame due at ``t`` (the world's current time), or None when none is due."""
        if t + 1e-9 < self._k_next / self.rate_hz:
            return None
        self._k_next = int(math.floor(t * self.rate_hz + 1e-6)) + 1
        return self.measure(t)

    def _chain(self, key: str) -> MissProcess:
        c = self._chains.get(key)
        if c is None:
            c = self._chains[key] = MissProcess()
        return c

    def measure(self, t: float) -> CameraObservation:
        """Detections of a frame taken now, regardless of the frame rate."""
        R, p = self.rig.pose(self.name)
        occ = self.truth.occluders(self.name)
        seen = set()
        dets = []
        # Static objects the fit saw as taken for balls (red boxes, roofs).
        objects = [o for o in self.truth.object_views(self.name, (R, p)) if o.kind.value in self.params.objects]
        ball_view = self.truth.ball_view(self.name, occ, (R, p))
        ball = None
        if ball_view is not None:
            seen.add("ball")
            ball = draw_detection(ball_view, self.params, self.rng, t, self._chain("ball"),
                                  on_object(ball_view, objects))
        if ball is not None:
            dets.append(ball)
        for name, v in self.truth.decoy_views(self.name, occ, (R, p)):
            seen.add(name)
            d = draw_detection(v, self.params, self.rng, t, self._chain(name), on_object(v, objects))
            if d is not None:
                dets.append(d)
        for ov in objects:
            seen.add(ov.name)
            d = draw_object_detection(ov, self.params.objects[ov.kind.value], self.params, self.rng, t,
                                      self._chain(ov.name))
            if d is not None:
                dets.append(d)
        # An object out of view starts afresh when it comes back.
        for key, c in self._chains.items():
            if key not in seen:
                c.reset()
        dets += draw_false_positives(self.params, self.K.width, self.K.height, self.rng, t)
        w_min = self.params.drone_stage_min_width_px
        boxes = ()
        if w_min is not None:
            dv = self.truth.drone_view(self.name, (R, p))
            if dv is not None and dv.in_image >= _WHOLE_IN_IMAGE and dv.box[2] - dv.box[0] >= w_min:
                # The cascade keeps the ball that hangs from the drone; the rest fits no drone.
                dets = [ball] if ball is not None else []
                boxes = ((*(float(x) for x in dv.box), _DRONE_SCORE),)
        dets.sort(key=lambda d: -d.score)
        self.n_frames += 1
        est = self.pose(t)
        return CameraObservation(t=t, camera=self.name, detections=tuple(dets), intrinsics=self.K,
                                 R_WC=est.R_WC, p_W=est.p_W, R_WB=est.R_WB, p_WB=est.p_WB,
                                 drone_boxes=boxes, drone_checked=w_min is not None)
